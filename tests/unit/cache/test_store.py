"""The cache's one owner: layout.json, named channels, checks consumers run at start."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from womd_tools.behaviour.frenet import PlanChannel
from womd_tools.cache.layout import AgentChannel, RouteChannel
from womd_tools.cache.store import LAYOUT_FILE, CacheError, CacheSplit, Layout, cache_dir

REPO = Path(__file__).resolve().parents[3]


def test_the_layout_names_what_the_enums_index(synth_cache):
    layout = Layout.read(cache_dir(synth_cache))
    assert (layout.time_step_s, layout.history_steps, layout.future_steps) == (0.1, 20, 50)
    for name, enum in (("routes", RouteChannel), ("agent_history", AgentChannel)):
        assert layout.arrays[name].channels == tuple(c.name.lower() for c in enum)
    assert layout.arrays["plan_target"].channels[PlanChannel.SPEED] == "speed"


def test_a_consumer_with_another_horizon_is_refused_in_one_line(synth_cache):
    layout = Layout.read(cache_dir(synth_cache))
    layout.require(future_steps=50, time_step_s=0.1)
    with pytest.raises(CacheError, match=r"T_f = 50 future steps; this consumer expects 30"):
        layout.require(future_steps=30)
    with pytest.raises(CacheError, match=r"time step of 0.1 s"):
        layout.require(time_step_s=0.2)


def _copy(synth_cache: Path, tmp_path: Path) -> Path:
    folder = tmp_path / "cache" / "x"
    shutil.copytree(cache_dir(synth_cache), folder)
    return folder


def test_reordered_channels_are_refused(synth_cache, tmp_path):
    folder = _copy(synth_cache, tmp_path)
    raw = json.loads((folder / LAYOUT_FILE).read_text())
    routes = next(a for a in raw["arrays"] if a["name"] == "routes")
    routes["channels"] = routes["channels"][::-1]
    (folder / LAYOUT_FILE).write_text(json.dumps(raw))
    with pytest.raises(CacheError, match="routes channels"):
        Layout.read(folder)


def test_a_truncated_array_is_named(synth_cache, tmp_path):
    folder = _copy(synth_cache, tmp_path)
    victim = next(folder.glob("split=train/*/route_points.npy"))
    victim.write_bytes(victim.read_bytes()[:200])
    with pytest.raises(CacheError, match=r"route_points\.npy: damaged"):
        CacheSplit(folder, "train")


def test_rows_gather_across_shards_in_the_order_given(synth_cache):
    split = CacheSplit(cache_dir(synth_cache), "train")
    order = np.arange(len(split))[::-1]
    rows = split.rows(order)
    whole = split.array("av_pose")
    np.testing.assert_array_equal(rows["av_pose"], whole[order])


@pytest.mark.timeout(600)
def test_train_py_prepares_missing_data_inside_hydra(synth_cache, tmp_path):
    """The researcher's command on a fresh data root: train.py runs the prepare job as a
    function call inside its own Hydra app (this once failed: GlobalHydra initialized)."""
    world, out = synth_cache / "world", tmp_path / "prepared"
    prepare = f"stage=windows +stages=[windows,maps,cache] input={world} out={out} progress=false"
    result = subprocess.run(
        [
            sys.executable,
            "train.py",
            "experiment=smoke",
            "debug=fast_dev_run",
            f"data.root={out}",
            f"data.prepare='{prepare}'",
            "logger.tensorboard=false",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert f"no cache under {out}" in result.stdout
    assert cache_dir(out).is_dir()
    # Lightning's lines once, in Hydra's format (its own console handler is taken off)
    assert (result.stdout + result.stderr).count("Seed set to 0") == 1


def test_train_py_names_a_missing_checkpoint_in_one_line(synth_cache, tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "train.py",
            "model=irl",
            "prediction=cmp",
            "prediction.checkpoint=/nonexistent.ckpt",
            "ranker=maxent",
            f"data.root={synth_cache}",
            "data.prepare=null",
            f"hydra.run.dir={tmp_path / 'run'}",
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 1
    assert result.stderr.strip().splitlines()[-1] == (
        "train.py: error: /nonexistent.ckpt: no such checkpoint"
    )


def test_a_cache_of_an_older_layout_is_passed_over(synth_cache, tmp_path):
    """After an upgrade the rebuilt cache sits beside the old one; readers take the one this
    code reads, and say what to do when there is only the old one."""
    current = cache_dir(synth_cache)
    root = tmp_path / "out"
    shutil.copytree(current, root / "cache" / current.name)
    old = root / "cache" / "0ld"
    shutil.copytree(current, old)
    raw = json.loads((old / LAYOUT_FILE).read_text())
    raw["version"] = 3
    (old / LAYOUT_FILE).write_text(json.dumps(raw))
    assert cache_dir(root) == root / "cache" / current.name
    shutil.rmtree(root / "cache" / current.name)
    with pytest.raises(CacheError, match=r"older version of this code \(layout 3, this code"):
        cache_dir(root)


def test_a_damaged_route_index_is_named_not_a_traceback(synth_cache, tmp_path):
    folder = _copy(synth_cache, tmp_path)
    victim = sorted(folder.glob("split=train/*/route_slot.npy"))[0]  # the first shard
    slot = np.load(victim)
    slot[0, 0, 0] = 10**6  # same size: only verify=true in the job would see it
    np.save(victim, slot)
    split = CacheSplit(folder, "train")
    with pytest.raises(CacheError, match=r"route_slot\.npy points past its routes"):
        split.rows([0])
