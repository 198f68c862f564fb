"""Executors run tasks: in this process, in a pool of worker processes, or on Ray.

All yield results as tasks complete; the runner does the bookkeeping (manifest, summary).
Inside :func:`one_start_per_job` the workers (a process pool, a local Ray instance) start at
the job's first parallel run and serve every later one (the scenario stages, then the
cache): a worker's start-up is paid once per job, not once per stage.
Pool workers are spawned (not forked) so that no state of the parent leaks into them; they
die with the parent (``PR_SET_PDEATHSIG`` on Linux, and a check that the parent is still
theirs), ignore Ctrl-C (which the terminal sends to the whole process group: the parent
decides) and are killed when the parent stops for any reason. On Ray a task that raises
(a lost node, an injected failure) is retried ``retries`` times; outputs are written under
temporary names and renamed when whole, so a retried task never leaves a partial or
doubled output.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

from womd_tools.configs import check_ranges, typed, within
from womd_tools.errors import ConfigError, MissingDependencyError

EXECUTORS = ("sequential", "process", "ray")
T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True, slots=True)
class Executor:
    """Where tasks run: ``sequential``, ``process`` (``workers`` processes) or ``ray``
    (``address`` of a cluster, or a local instance of ``workers`` CPUs; ``retries``)."""

    kind: str = "sequential"
    workers: int = within(1, 1024, default=1)
    address: str | None = None
    retries: int = within(0, 100, default=0)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.kind not in EXECUTORS:
            raise ConfigError(f"executor.kind {self.kind!r} is not one of {EXECUTORS}")

    def run(self, work: Callable[[T], R], tasks: Sequence[T]) -> Iterator[R]:
        """``work(task)`` for every task; results in the order tasks complete."""
        if self.kind == "ray" and tasks:
            return _ray(work, tasks, self.workers, self.address, self.retries)
        if self.kind == "process" and self.workers > 1 and len(tasks) > 1:
            return _process_pool(work, tasks, self.workers)
        return (work(task) for task in tasks)


@dataclass
class _JobWorkers:
    """What :func:`one_start_per_job` keeps between the runs of one job."""

    pool: ProcessPoolExecutor | None = None
    ray_started: bool = False


_JOB: list[_JobWorkers] = []  # the job being run, if it asked for one start


@contextmanager
def one_start_per_job() -> Iterator[None]:
    """Workers started inside serve every later run inside, and stop when it ends."""
    job = _JobWorkers()
    _JOB.append(job)
    try:
        yield
    finally:
        _JOB.remove(job)
        if job.pool is not None:
            job.pool.shutdown(wait=True)
        if job.ray_started:
            import ray

            ray.shutdown()


def _new_pool(workers: int) -> ProcessPoolExecutor:
    return ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_start_worker,
        initargs=(os.getpid(),),
    )


def _process_pool(work: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterator[R]:
    job = _JOB[-1] if _JOB else None
    if job is not None:
        job.pool = pool = job.pool or _new_pool(workers)
    else:
        pool = _new_pool(min(workers, len(tasks)))
    try:
        with _workers_start_ignoring_signals():
            futures = [pool.submit(work, task) for task in tasks]  # spawns missing workers
        for future in as_completed(futures):
            yield future.result()
    except BaseException:
        # Ctrl-C, SIGTERM, a failed task, a consumer that stopped: no worker goes on
        # writing after its job has ended (``_processes`` is the pool's own table).
        for process in list(getattr(pool, "_processes", {}).values()):
            process.kill()
        pool.shutdown(wait=True, cancel_futures=True)
        if job is not None:
            job.pool = None
        raise
    if job is None:
        pool.shutdown(wait=True)


_PR_SET_PDEATHSIG = 1
_PARENT_DECIDES = (signal.SIGINT, signal.SIGTERM)


@contextmanager
def _workers_start_ignoring_signals() -> Iterator[None]:
    """Workers spawned inside start with SIGINT and SIGTERM ignored (the one disposition
    that survives ``exec``), so that a Ctrl-C to the process group during their start-up
    imports never reaches them; the parent holds the signals blocked meanwhile (Linux keeps
    a blocked signal pending even while ignored) and takes them once it is done."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _PARENT_DECIDES)
    handlers = {sig: signal.signal(sig, signal.SIG_IGN) for sig in _PARENT_DECIDES}
    try:
        yield
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler if handler is not None else signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)


def _start_worker(parent: int) -> None:
    """Runs first in every pool worker: leave Ctrl-C and SIGTERM to the parent (which
    kills its workers when it stops), die with the parent."""
    for sig in _PARENT_DECIDES:
        signal.signal(sig, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)
    watch = threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True)
    watch.start()  # elsewhere than Linux, the only guard


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)


def _ray(
    work: Callable[[T], R], tasks: Sequence[T], workers: int, address: str | None, retries: int
) -> Iterator[R]:
    try:
        import ray
    except ImportError as err:
        raise MissingDependencyError(
            "executor=ray needs Ray: pip install -e '.[ray]' (or 'ray[default]')"
        ) from err
    job = _JOB[-1] if _JOB else None
    started_here = not ray.is_initialized()
    if started_here:
        # Workers see the settings that steer this process (fault points, conf location).
        env = {k: v for k, v in os.environ.items() if k.startswith("WOMD_")}
        options: dict[str, Any] = {
            "address": address,
            "runtime_env": {"env_vars": env},
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        if address is None:
            options["num_cpus"] = workers
        ray.init(**options)
        if job is not None:  # the job stops it when it ends
            job.ray_started, started_here = True, False
    try:
        remote = ray.remote(max_retries=retries, retry_exceptions=True)(work)
        pending = [remote.remote(task) for task in tasks]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    finally:
        if started_here:
            ray.shutdown()


def executor_from(raw: dict[str, Any]) -> Executor:
    """The ``executor`` group of a composed config (``conf/executor/*.yaml``), validated."""
    return typed(Executor, raw, "executor")
