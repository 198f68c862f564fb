"""Executors run shard tasks: in this process, or in a pool of worker processes.

Both yield results as shards complete; the runner does the bookkeeping. Workers are
spawned (not forked) so that no state of the parent leaks into them.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

from womd_tools.jobs.shard import ShardResult, ShardTask, run_shard


def run_sequential(tasks: Sequence[ShardTask]) -> Iterator[ShardResult]:
    for task in tasks:
        yield run_shard(task)


def run_process_pool(tasks: Sequence[ShardTask], workers: int) -> Iterator[ShardResult]:
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = [pool.submit(run_shard, task) for task in tasks]
        for future in as_completed(futures):
            yield future.result()


def run_tasks(tasks: Sequence[ShardTask], kind: str, workers: int) -> Iterator[ShardResult]:
    if kind == "process" and workers > 1 and len(tasks) > 1:
        return run_process_pool(tasks, workers)
    return run_sequential(tasks)
