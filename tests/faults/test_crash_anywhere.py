"""Crash anywhere: a job killed with SIGKILL at 20 points over its life, then rerun, gives
exactly the contents of an uninterrupted run, and never shows a partial file under a final
name. Points are deterministic (``WOMD_PREP_CRASH=<point>:<n>``, womd_tools.faults)."""

from __future__ import annotations

import os
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from tests.shards import prep_contents, temporaries, write_shards
from womd_tools.cache.packing import stored_layout
from womd_tools.cli.main import main
from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig

STAGES = "+stages=[windows,maps,cache]"
KEYS = ["scenario_id", "window_index"]

# (point, n): the n-th time the process passes the point. Spread over the whole life of a
# 4-shard windows + maps + cache job: between records, while Parquet row groups are being
# written, just before a rename into place, between a shard's outputs and its manifest
# entry, right after an entry, and while the cache arrays are written.
KILL_POINTS = [
    ("record", 1),
    ("record", 4),
    ("record", 7),
    ("record", 12),
    ("parquet_row_group", 1),
    ("parquet_row_group", 3),
    ("parquet_row_group", 6),
    ("before_rename", 1),
    ("before_rename", 2),
    ("before_rename", 5),
    ("before_rename", 9),
    ("before_manifest", 1),
    ("before_manifest", 4),
    ("after_manifest", 1),
    ("after_manifest", 3),
    ("cache_array", 1),
    ("cache_array", 8),
    ("cache_array", 30),
    ("cache_array", 60),
    ("cache_array", 45),
]


def _job(shards, out, env=None):
    command = [
        sys.executable,
        "-m",
        "womd_tools.cli.main",
        "stage=windows",
        STAGES,
        f"input={shards}",
        f"out={out}",
        "progress=false",
    ]
    return subprocess.run(
        command, capture_output=True, text=True, env={**os.environ, **(env or {})}
    )


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("crash_input")
    write_shards(folder, scenario_bytes, 4, 3)
    return folder


@pytest.fixture(scope="module")
def reference(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("crash_reference")
    assert main(["stage=windows", STAGES, f"input={shards}", f"out={out}", "progress=false"]) == 0
    return prep_contents(out)


CACHE_FILES = {spec.name for spec in stored_layout(WindowConfig(), MapConfig())}


def _no_partial_file_under_a_final_name(out):
    for path in list((out / "windows").rglob("*.parquet")) + list(
        (out / "maps").rglob("*.parquet")
    ):
        if not path.name.startswith("."):
            pq.read_metadata(path)  # a complete file: its footer is there
    layout = out / "cache"
    for shard in (
        p for p in layout.glob("*/split=*/*") if p.is_dir() and not p.name.startswith(".")
    ):
        found = {p.stem for p in shard.glob("*.npy")}
        assert found == CACHE_FILES, f"{shard} is incomplete"


@pytest.mark.slow
@pytest.mark.parametrize(("point", "nth"), KILL_POINTS, ids=[f"{p}-{n}" for p, n in KILL_POINTS])
def test_killed_then_rerun_equals_uninterrupted(shards, reference, tmp_path, point, nth):
    killed = _job(shards, tmp_path, {"WOMD_PREP_CRASH": f"{point}:{nth}"})
    assert killed.returncode == -9, f"never reached {point}:{nth}\n{killed.stderr[-2000:]}"
    _no_partial_file_under_a_final_name(tmp_path)
    resumed = _job(shards, tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert prep_contents(tmp_path) == reference
    assert not temporaries(tmp_path), "a temporary was left behind"
