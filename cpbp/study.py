"""A study: the steps of an experiment (make a world, prepare it, train networks, run the
reports) as one Hydra config, run in order under one output root, each step once.

``python study.py study=fusion`` runs ``conf/study/fusion.yaml``. A study lists its steps;
each runs one of this project's programs (``womd-prep``, ``train.py``, ``evaluate.py``, a
``python -m`` module) with its arguments, in a fresh process, its output in
``ROOT/logs/NAME.log``. A step that finishes leaves ``ROOT/.study/NAME.done`` and its wall
time in ``ROOT/times.tsv``; a rerun skips it, so an interrupted study resumes where it
stopped (a step cut off midway runs again). Once a step runs, every step after it runs
again too: it may read what that step made (a report after a step that ran late).
Consecutive steps with the same ``parallel`` mark (``true``, or a name that keeps one run of
them apart from the next: ``parallel: scoring`` after ``parallel: true``) run
``study.parallel`` at a time; the steps named in ``study.skip`` are left out this time.

In a step's arguments, ``{seed}`` is one of ``study.seeds`` (the step runs once per seed
when its name holds ``{seed}``; in a step run once, the first), ``{first_seed}`` the first,
and ``{seeds:TEXT}`` the comma-joined TEXT for every seed, ``%`` standing for the seed (a
list of checkpoints). Lists among the arguments (an interpolated shared list,
``${study.training}``) are spliced in.

A SIGINT or SIGTERM to the study (Ctrl-C, a scheduler's stop) is passed on to the steps
running then, each in a process group of its own, so that none is left running; the study
waits for them, starts no more and ends with 130 or 143. Those steps are not marked done
and run again next time.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from womd_tools.errors import ConfigError, WomdError

# Where each program of a step is: this interpreter, and the checkout's entry scripts.
_PROGRAMS = {
    "womd-prep": ["-m", "womd_tools.cli.main"],
    "train": ["-c", "from cpbp.cli import train; train()"],
    "evaluate": ["-c", "from cpbp.cli import evaluate; evaluate()"],
    "module": ["-m"],
    "python": [],
}
_SEEDS = re.compile(r"\{seeds:([^}]*)\}")


class StepFailed(WomdError):
    """A step's program ended with an error; its log says why."""


class StudyStopped(WomdError):
    """The study received a SIGINT or SIGTERM; the steps running then were stopped too."""

    def __init__(self, signum: int, stopped: list[str]) -> None:
        self.exit_status = 128 + signum
        name = signal.Signals(signum).name
        running = ", ".join(stopped) if stopped else "none"
        super().__init__(
            f"stopped by {name}; the steps running then ({running}) were stopped too and "
            "run again next time"
        )


class _Children:
    """The steps' processes running now; a signal to the study is passed on to them."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.running: dict[subprocess.Popen[bytes], str] = {}
        self.received: int | None = None
        self.stopped: list[str] = []

    def start(self, name: str, command: list[str], **kwargs: Any) -> subprocess.Popen[bytes] | None:
        """The step's process, in a process group of its own (a terminal's Ctrl-C reaches
        the study alone, which passes it on once); None once a signal has come."""
        with self.lock:
            if self.received is not None:
                return None
            child = subprocess.Popen(command, start_new_session=True, **kwargs)
            self.running[child] = name
            return child

    def finish(self, child: subprocess.Popen[bytes]) -> int:
        code = child.wait()
        with self.lock:
            del self.running[child]
        return code

    def forward(self, signum: int, _frame: Any = None) -> None:
        with self.lock:
            if self.received is None:
                self.received = signum
            for child, name in self.running.items():
                if name not in self.stopped:
                    self.stopped.append(name)
                with contextlib.suppress(ProcessLookupError):  # it has just ended
                    os.killpg(child.pid, signum)


@dataclass(frozen=True)
class Step:
    name: str  # unique within the study; its log and done marker are named after it
    program: str  # a key of _PROGRAMS
    args: tuple[str, ...]
    parallel: str = ""  # may run beside the steps next to it with the same mark ("": alone)
    threads: int | None = None  # OMP/MKL threads of its process (None: the library's choice)
    stdout: str | None = None  # a file for its standard output (else its log)


@dataclass(frozen=True)
class Study:
    root: Path
    seeds: tuple[int, ...]
    steps: tuple[Step, ...]
    parallel: int = 1
    skip: frozenset[str] = frozenset()  # steps not run this time (nor marked done)

    @classmethod
    def of(cls, cfg: Any) -> Study:
        """The study of a composed ``study`` config node, its seeds expanded."""
        seeds = tuple(int(s) for s in cfg.get("seeds") or [0])
        steps: list[Step] = []
        for i, node in enumerate(cfg.get("steps") or []):
            name, program = node.get("name"), node.get("run")
            if not name or program not in _PROGRAMS:
                raise ConfigError(
                    f"study.steps[{i}] needs a name and run: one of {sorted(_PROGRAMS)}, "
                    f"got name={name!r} run={program!r}"
                )
            per_seed = "{seed}" in name
            for seed in seeds if per_seed else seeds[:1]:
                expand = _expander(seed, seeds)
                steps.append(
                    Step(
                        name=expand(name),
                        program=program,
                        args=tuple(expand(a) for a in _flat(node.get("args") or [])),
                        parallel=_parallel_mark(node.get("parallel", False)),
                        threads=node.get("threads"),
                        stdout=expand(node.stdout) if node.get("stdout") else None,
                    )
                )
        names = [s.name for s in steps]
        if len(set(names)) != len(names):
            raise ConfigError(
                f"study: step names repeat: {sorted(n for n in set(names) if names.count(n) > 1)}"
            )
        parallel = int(cfg.get("parallel", 1))
        if parallel < 1:
            raise ConfigError(f"study.parallel must be at least 1, got {parallel}")
        skip = frozenset(str(n) for n in cfg.get("skip") or [])
        if unknown := sorted(skip - set(names)):
            raise ConfigError(f"study.skip: no such steps {unknown}; the steps: {names}")
        return cls(Path(str(cfg.root)), seeds, tuple(steps), parallel, skip)

    def done(self, step: Step) -> Path:
        return self.root / ".study" / f"{_file_name(step.name)}.done"

    def log(self, step: Step) -> Path:
        return self.root / "logs" / f"{_file_name(step.name)}.log"

    def run(self, echo: Any = print) -> None:
        """Every step not done yet, in order; raises StepFailed naming the first that fails
        (the parallel steps beside it are let finish)."""
        (self.root / ".study").mkdir(parents=True, exist_ok=True)
        (self.root / "logs").mkdir(exist_ok=True)
        children = _Children()
        before = {n: signal.signal(n, children.forward) for n in (signal.SIGINT, signal.SIGTERM)}
        try:
            self._run_groups(children, echo)
        finally:
            for signum, handler in before.items():
                signal.signal(signum, handler)
        if children.received is not None:
            raise StudyStopped(children.received, children.stopped)

    def _run_groups(self, children: _Children, echo: Any) -> None:
        ran = False  # once a step runs, the steps after it may read what it made: they run too
        for group in _groups(self.steps):
            todo = [
                s for s in group if s.name not in self.skip and (ran or not self.done(s).is_file())
            ]
            for s in group:
                if s.name in self.skip:
                    echo(f"study: {s.name}: skipped (study.skip)")
                elif s not in todo:
                    echo(f"study: {s.name}: done before, skipped")
            ran |= bool(todo)
            workers = self.parallel if len(todo) > 1 else 1
            with ThreadPoolExecutor(max_workers=workers) as pool:
                ends = list(pool.map(lambda s: self._run_one(s, children, echo), todo))
            if children.received is not None:
                return
            if failures := [f for f in ends if f]:
                raise StepFailed("; ".join(failures))

    def _run_one(self, step: Step, children: _Children, echo: Any) -> str | None:
        """Runs ``step``; None when it succeeded (or never started: the study was
        stopped), else the line that says where it failed."""
        if children.received is not None:
            return None
        command = [sys.executable, *_PROGRAMS[step.program], *step.args]
        env = dict(os.environ)
        if step.threads:
            env |= {"OMP_NUM_THREADS": str(step.threads), "MKL_NUM_THREADS": str(step.threads)}
        log = self.log(step)
        echo(f"study: {step.name}: running (log {log})")
        start = time.monotonic()
        with log.open("w") as err:
            err.write(" ".join(command) + "\n")
            err.flush()
            out = Path(step.stdout).open("w") if step.stdout else err  # noqa: SIM115
            try:
                child = children.start(step.name, command, stdout=out, stderr=err, env=env)
                code = None if child is None else children.finish(child)
            finally:
                if out is not err:
                    out.close()
        seconds = round(time.monotonic() - start)
        if code is None or children.received is not None:
            return None  # stopped: not done, it runs again next time
        if code != 0:
            return f"{step.name} failed with exit status {code}: see {log}"
        with (self.root / "times.tsv").open("a") as times:
            times.write(f"{step.name}\t{seconds}\n")
        self.done(step).write_text(" ".join(command) + "\n")
        echo(f"study: {step.name}: done in {seconds} s")
        return None


def _flat(args: Iterable[Any]) -> list[str]:
    """The arguments with any list among them spliced in, at any depth."""
    out: list[str] = []
    for a in args:
        if isinstance(a, str):
            out.append(a)
        elif isinstance(a, Iterable):
            out.extend(_flat(a))
        else:
            out.append(str(a))
    return out


def _expander(seed: int, seeds: Sequence[int]) -> Any:
    def expand(text: str) -> str:
        text = _SEEDS.sub(lambda m: ",".join(m.group(1).replace("%", str(s)) for s in seeds), text)
        return text.replace("{seed}", str(seed)).replace("{first_seed}", str(seeds[0]))

    return expand


def _groups(steps: Sequence[Step]) -> list[list[Step]]:
    """The steps in order, runs of consecutive steps with the same parallel mark together."""
    groups: list[list[Step]] = []
    for s in steps:
        if s.parallel and groups and groups[-1][0].parallel == s.parallel:
            groups[-1].append(s)
        else:
            groups.append([s])
    return groups


def _parallel_mark(value: Any) -> str:
    """A step's ``parallel``: false (alone), true, or the name of its run of steps."""
    if value is None or value is False:
        return ""
    return "true" if value is True else str(value)


def _file_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)
