"""Work started once per job: one worker pool for all of a job's parallel runs, and the cache
built per shard in the scenario pass, with summaries that say what ran."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from tests.shards import cache_arrays, write_shards
from womd_tools.cache.write import BATCH_WINDOWS
from womd_tools.cli.main import main
from womd_tools.jobs.executors import Executor, one_start_per_job

FULL = "+stages=[windows,maps,cache]"


def worker_pid(_: int) -> int:
    time.sleep(0.2)  # long enough that every worker of the pool takes a task
    return os.getpid()


def test_a_job_keeps_its_workers_between_runs():
    pool = Executor(kind="process", workers=2)
    with one_start_per_job():
        first = set(pool.run(worker_pid, range(4)))
        second = set(pool.run(worker_pid, range(4)))
    assert len(first) == 2
    assert second == first
    # Outside a job each run starts (and stops) its own workers.
    assert set(pool.run(worker_pid, range(4))).isdisjoint(first)


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes) -> Path:
    folder = tmp_path_factory.mktemp("input")
    write_shards(folder, scenario_bytes, 3, 2)
    return folder


def _job(shards: Path, out: Path, *extra: str) -> int:
    return main(["stage=windows", FULL, f"input={shards}", f"out={out}", "progress=false", *extra])


def test_the_cache_follows_each_shard_and_says_it_ran(shards, tmp_path, capsys):
    assert _job(shards, tmp_path, "executor=process", "executor.workers=2") == 0
    lines = capsys.readouterr().out.splitlines()
    (cache,) = [line for line in lines if line.startswith("cache:")]
    assert "3 shards (3 run, 0 up to date)" in cache
    assert "18 windows" in cache
    assert _job(shards, tmp_path) == 0
    (cache,) = [line for line in capsys.readouterr().out.splitlines() if line.startswith("cache:")]
    assert "(0 run, 3 up to date)" in cache


def test_the_cache_is_the_same_built_in_the_pass_or_on_its_own(shards, tmp_path, capsys):
    """The folder stage alone, on tables a windows + maps job made, gives the same files as
    the cache that followed each shard in the pass."""
    assert _job(shards, tmp_path / "pass") == 0
    tables = ["stage=windows", "+stages=[windows,maps]", f"input={shards}", "progress=false"]
    assert main([*tables, f"out={tmp_path / 'alone'}"]) == 0
    assert (
        main(["stage=cache", f"input={shards}", f"out={tmp_path / 'alone'}", "progress=false"]) == 0
    )
    *_, cache = [line for line in capsys.readouterr().out.splitlines() if line.startswith("cache:")]
    assert "(3 run, 0 up to date)" in cache  # the last job: the cache stage alone
    assert cache_arrays(tmp_path / "pass") == cache_arrays(tmp_path / "alone")


def test_a_cache_of_many_batches_built_in_the_pass_equals_the_tables(
    scenario_bytes, tmp_path, capsys
):
    """Past one batch of windows per split, the pass builds its arrays batch by batch from
    the rows in memory as they come (across records), and the tables give the same."""
    write_shards(tmp_path / "in", scenario_bytes, 1, 20)  # 60 windows over the splits
    shards = tmp_path / "in"
    assert _job(shards, tmp_path / "pass") == 0
    tables = ["stage=windows", "+stages=[windows,maps]", f"input={shards}", "progress=false"]
    assert main([*tables, f"out={tmp_path / 'alone'}"]) == 0
    assert (
        main(["stage=cache", f"input={shards}", f"out={tmp_path / 'alone'}", "progress=false"]) == 0
    )
    built = cache_arrays(tmp_path / "pass")
    assert built == cache_arrays(tmp_path / "alone")
    rows = [shape[0] for name, (shape, _, _) in built.items() if name.endswith("av_pose.npy")]
    assert max(rows) > 2 * BATCH_WINDOWS, rows
