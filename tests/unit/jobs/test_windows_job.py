from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import duckdb
import polars as pl
import pyarrow.parquet as pq
import pytest

from tests.shards import temporaries, write_shards
from womd_tools.cli.main import main
from womd_tools.tables.content import read_table, windows_content_hash
from womd_tools.tables.schemas import SCHEMA_VERSION

NUM_SHARDS, PER_SHARD = 4, 3


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes) -> Path:
    folder = tmp_path_factory.mktemp("input")
    write_shards(folder, scenario_bytes, NUM_SHARDS, PER_SHARD)
    return folder


@pytest.fixture(scope="module")
def reference(tmp_path_factory, shards) -> tuple[Path, str]:
    """An uninterrupted sequential run: the contents every other run must equal."""
    out = tmp_path_factory.mktemp("reference")
    assert run(shards, out) == 0
    return out, windows_content_hash(out)


def run(input_path: Path | str, out: Path, *extra: str) -> int:
    return main(["stage=windows", f"input={input_path}", f"out={out}", "progress=false", *extra])


def run_subprocess(input_path: Path, out: Path, *extra: str, env: dict[str, str] | None = None):
    args = [
        sys.executable,
        "-m",
        "womd_tools.cli.main",
        "stage=windows",
        f"input={input_path}",
        f"out={out}",
        "progress=false",
        *extra,
    ]
    return subprocess.run(args, capture_output=True, text=True, env={**os.environ, **(env or {})})


def test_windows_land_hive_partitioned_with_manifest(reference):
    out, _ = reference
    table = read_table(out, "windows")
    assert table.num_rows == NUM_SHARDS * PER_SHARD * 3
    assert set(table.column("split").to_pylist()) <= {"train", "test"}
    files = sorted(p.relative_to(out).as_posix() for p in (out / "windows").rglob("*.parquet"))
    assert all(f.startswith(("windows/split=train/", "windows/split=test/")) for f in files)
    meta = pq.read_schema(out / files[0]).metadata
    assert meta[b"schema_version"] == SCHEMA_VERSION.encode()
    assert len(meta[b"config_hash"]) == 16
    entries = sorted((out / "_manifest" / "windows").glob("*.json"))
    assert len(entries) == NUM_SHARDS
    entry = json.loads(entries[0].read_text())
    assert entry["records"] == PER_SHARD
    assert entry["input"]["size"] > 0
    assert len(entry["input_crc32c"]) == 8
    assert entry["code_version"].startswith("womd_tools ")
    assert pq.ParquetFile(out / files[0]).metadata.row_group(0).column(0).compression == "ZSTD"


def test_no_scenario_straddles_splits(reference):
    out, _ = reference
    df = pl.from_arrow(read_table(out, "windows").select(["scenario_id", "split"]))
    assert df.group_by("scenario_id").agg(pl.col("split").n_unique()).get_column("split").max() == 1


def test_rerun_does_nothing_and_force_redoes_all(reference, shards, capsys):
    out, digest = reference
    assert run(shards, out) == 0
    assert "(0 run, 4 up to date)" in capsys.readouterr().out
    assert run(shards, out, "force=true") == 0
    assert "(4 run, 0 up to date)" in capsys.readouterr().out
    assert windows_content_hash(out) == digest


def test_two_workers_give_identical_contents(reference, shards, tmp_path):
    _, digest = reference
    assert run(shards, tmp_path, "executor=process", "executor.workers=2") == 0
    assert windows_content_hash(tmp_path) == digest


@pytest.mark.parametrize(
    "crash",
    ["record:5", "parquet_row_group:3", "before_rename:2", "before_manifest:2", "after_manifest:3"],
)
def test_killed_job_resumes_to_exactly_the_uninterrupted_contents(
    reference, shards, tmp_path, crash
):
    _, digest = reference
    killed = run_subprocess(shards, tmp_path, env={"WOMD_PREP_CRASH": crash})
    assert killed.returncode == -9, killed.stderr
    # Whatever is visible under a final name is a complete Parquet file.
    for path in (tmp_path / "windows").rglob("*.parquet"):
        if not path.name.startswith("."):
            pq.read_metadata(path)
    resumed = run_subprocess(shards, tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert windows_content_hash(tmp_path) == digest
    assert not temporaries(tmp_path), "a temporary was left behind"


def test_bad_records_are_quarantined_and_the_rest_processed(tmp_path, scenario_bytes, capsys):
    inputs = tmp_path / "in"
    write_shards(inputs, scenario_bytes, 2, 3, corrupt=1)
    out = tmp_path / "out"
    assert run(inputs, out, "max_error_share=0.5") == 0
    assert "6 records, 1 quarantined" in capsys.readouterr().out
    quarantine = read_table(out, "quarantine").to_pylist()
    assert len(quarantine) == 1
    row = quarantine[0]
    assert row["source_path"].endswith("training.tfrecord-00000-of-00002")
    assert (row["source_record"], row["source_offset"], row["error_type"]) == (0, 0, "DecodeError")
    assert read_table(out, "windows").num_rows == 5 * 3
    # Above the threshold the job still writes everything, then exits non-zero.
    assert run(inputs, tmp_path / "strict", "max_error_share=0.1") == 1
    assert "above max_error_share=0.1" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message", "status"),
    [
        (["input=/no/such/file"], "input /no/such/file: no such file", 1),
        (["windows.strid=3"], "invalid configuration", 2),
        (["input=/tmp", "windows.stride=0"], "windows.stride must be in [1, 199]", 2),
        (["executor=ray"], "invalid configuration", 2),
        ([], "invalid configuration", 2),  # input= is required
    ],
)
def test_bad_invocations_stop_before_any_work(tmp_path, capsys, args, message, status):
    """Exit status 1 for input that cannot be used, 2 for a usage error (a setting)."""
    out = tmp_path / "out"
    argv = ["stage=windows", f"out={out}", "progress=false", *args]
    assert main(argv) == status
    err = capsys.readouterr().err
    assert message in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_empty_input_is_refused(tmp_path, capsys):
    empty = tmp_path / "empty.tfrecord"
    empty.write_bytes(b"")
    assert run(empty, tmp_path / "out") == 1
    assert "is empty (0 bytes)" in capsys.readouterr().err


def test_unwritable_output_is_refused(tmp_path, capsys, shards):
    # (a path under a regular file: unwritable even for root, unlike a read-only folder)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert run(shards, blocker / "out") == 1
    assert "cannot write there" in capsys.readouterr().err


def test_lock_keeps_a_second_job_off_the_output(tmp_path, shards, capsys):
    out = tmp_path / "out"
    out.mkdir()
    import socket

    (out / "_lock").write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname()}))
    assert run(shards, out) == 1
    assert "another job holds the output" in capsys.readouterr().err
    # A lock whose owner is dead is taken over.
    (out / "_lock").write_text(json.dumps({"pid": 2**22 + 12345, "host": socket.gethostname()}))
    assert run(shards, out) == 0
    assert not (out / "_lock").exists()


def test_changed_config_is_refused_until_forced(reference, shards, tmp_path, capsys):
    out = tmp_path / "out"
    assert run(shards, out) == 0
    assert run(shards, out, "windows.stride=5") == 1
    assert "use another out= or force=true" in capsys.readouterr().err
    assert run(shards, out, "windows.stride=5", "force=true") == 0
    assert read_table(out, "windows").num_rows == NUM_SHARDS * PER_SHARD * 5


def test_readme_queries_run(reference):
    out, _ = reference
    # polars: lazy scan with hive partitioning
    per_split = (
        pl.scan_parquet(f"{out}/windows/**/*.parquet", hive_partitioning=True)
        .filter(pl.col("num_vehicles") >= 5)
        .group_by("split")
        .agg(pl.len().alias("windows"), pl.col("av_mean_speed_mps").mean().alias("speed"))
        .collect()
    )
    assert per_split.get_column("windows").sum() == NUM_SHARDS * PER_SHARD * 3
    # DuckDB SQL over the same files
    rows = duckdb.sql(
        f"SELECT split, count(*) AS n, avg(num_agents) AS agents "
        f"FROM read_parquet('{out}/windows/*/*.parquet', hive_partitioning = true) "
        f"GROUP BY split ORDER BY split"
    ).fetchall()
    assert sum(n for _, n, _ in rows) == NUM_SHARDS * PER_SHARD * 3
    first_x = duckdb.sql(
        f"SELECT history_x[1][20] AS av_x_now, av_x "
        f"FROM read_parquet('{out}/windows/*/*.parquet') LIMIT 1"
    ).fetchall()[0]
    assert first_x[0] == first_x[1]
