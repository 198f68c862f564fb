"""executor=ray on a real local Ray instance (2 CPUs): the same contents as the process
pool, and a task that fails once is retried with nothing lost or doubled."""

from __future__ import annotations

import numpy as np
import pytest

from tests.shards import write_shards
from womd_tools.cli.main import main
from womd_tools.tables.content import content_hash, read_table

pytest.importorskip("ray")

STAGES = "+stages=[windows,maps,cache]"


def _contents(out):
    keys = ["scenario_id", "window_index"]
    return content_hash(read_table(out, "windows"), keys), content_hash(
        read_table(out, "maps"), keys
    )


def _cache(out):
    return {
        p.relative_to(out).as_posix(): np.load(p) for p in sorted((out / "cache").rglob("*.npy"))
    }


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
    assert _contents(out) == _contents(process_run)
    ray_cache, process_cache = _cache(out), _cache(process_run)
    assert ray_cache.keys() == process_cache.keys()
    for name, array in ray_cache.items():
        np.testing.assert_array_equal(array, process_cache[name])


def test_a_task_that_fails_once_is_retried(shards, process_run, tmp_path, monkeypatch):
    markers = tmp_path / "failed"
    markers.mkdir()
    monkeypatch.setenv("WOMD_PREP_FAIL_ONCE", str(markers))
    out = tmp_path / "ray"
    args = ["executor=ray", "executor.workers=2", "executor.retries=2", "progress=false"]
    assert main(["stage=windows", STAGES, f"input={shards}", f"out={out}", *args]) == 0
    # Every shard task failed once and ran again; the contents are whole, none doubled.
    assert len(list(markers.iterdir())) == 4
    assert _contents(out) == _contents(process_run)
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
