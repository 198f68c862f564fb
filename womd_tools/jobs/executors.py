"""Executors run tasks: in this process, or in a pool of worker processes.

Both yield results as tasks complete; the runner does the bookkeeping. Workers are spawned
(not forked) so that no state of the parent leaks into them.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_tasks(work: Callable[[T], R], tasks: Sequence[T], kind: str, workers: int) -> Iterator[R]:
    if kind == "process" and workers > 1 and len(tasks) > 1:
        return _process_pool(work, tasks, workers)
    return (work(task) for task in tasks)


def _process_pool(work: Callable[[T], R], tasks: Sequence[T], workers: int) -> Iterator[R]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=context) as pool:
        futures = [pool.submit(work, task) for task in tasks]
        for future in as_completed(futures):
            yield future.result()
