"""executor=ray on a real local Ray instance (2 CPUs): the same contents as the process
pool, and a task that fails once is retried with nothing lost or doubled."""

from __future__ import annotations

import re

import pytest

from tests.shards import cache_arrays, table_hashes, write_shards
from womd_tools.cli.main import main
from womd_tools.tables.content import read_table

pytest.importorskip("ray")

STAGES = "+stages=[windows,maps,cache]"


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("ray_input")
    write_shards(folder, scenario_bytes, 4, 2)
    return folder


@pytest.fixture(scope="module")
def process_run(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("process")
    args = ["executor=process", "executor.workers=2", "progress=false"]
    assert main(["stage=windows", STAGES, f"input={shards}", f"out={out}", *args]) == 0
    return out


def test_ray_gives_the_process_pools_contents(shards, process_run, tmp_path):
    out = tmp_path / "ray"
    args = ["executor=ray", "executor.workers=2", "progress=false"]
    assert main(["stage=windows", STAGES, f"input={shards}", f"out={out}", *args]) == 0
    assert table_hashes(out) == table_hashes(process_run)
    assert cache_arrays(out) == cache_arrays(process_run)


def test_a_task_that_fails_once_is_retried(shards, process_run, tmp_path, monkeypatch):
    markers = tmp_path / "failed"
    markers.mkdir()
    monkeypatch.setenv("WOMD_PREP_FAIL_ONCE", str(markers))
    out = tmp_path / "ray"
    args = ["executor=ray", "executor.workers=2", "executor.retries=2", "progress=false"]
    assert main(["stage=windows", STAGES, f"input={shards}", f"out={out}", *args]) == 0
    # Every shard task failed once and ran again; the contents are whole, none doubled.
    assert len(list(markers.iterdir())) == 4
    assert table_hashes(out) == table_hashes(process_run)
    windows = read_table(out, "windows")
    keys = list(
        zip(windows["scenario_id"].to_pylist(), windows["window_index"].to_pylist(), strict=True)
    )
    assert len(keys) == len(set(keys)) == 4 * 2 * 3


def test_without_retries_the_failure_stops_the_job(shards, tmp_path, monkeypatch):
    import ray.exceptions

    markers = tmp_path / "failed"
    markers.mkdir()
    monkeypatch.setenv("WOMD_PREP_FAIL_ONCE", str(markers))
    args = ["executor=ray", "executor.workers=2", "executor.retries=0", "progress=false"]
    with pytest.raises(ray.exceptions.RayTaskError, match="injected failure"):
        main(["stage=windows", f"input={shards}", f"out={tmp_path / 'out'}", *args])


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("executor.kind=rya", "executor.kind 'rya' is not one of"),
        ("executor.workers=0", "executor.workers must be in [1, 1024]"),
    ],
)
@pytest.mark.parametrize("command", ["synth", "stage"])
def test_every_command_validates_its_executor_once(tmp_path, command, override, message):
    """One parser for the executor group: synth once ran ``executor.kind=rya`` sequentially."""
    from womd_tools.errors import ConfigError
    from womd_tools.jobs.compose import compose
    from womd_tools.jobs.synth_job import compose_synth

    def make() -> object:
        if command == "synth":
            return compose_synth([f"out={tmp_path}", override])
        return compose([f"input={tmp_path}", f"out={tmp_path}", override])

    with pytest.raises(ConfigError, match=re.escape(message)):
        make()
