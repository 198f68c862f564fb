"""Outputs in an object store: a real S3-compatible server on the loopback address (moto in
server mode, ``tests/s3.py``), reached through pyarrow.fs and polars exactly as a bucket.

A job writes there, is killed, is rerun, and holds what the same job run locally holds;
readers see only committed files; the cache is built locally from the bucket's tables."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import polars as pl
import pytest

from tests.s3 import new_bucket, s3_server
from tests.shards import cache_arrays, process_group_gone, table_hashes, write_shards
from womd_tools.io.output import Output
from womd_tools.jobs.manifest import committed_files, committed_outputs, read_entries
from womd_tools.tables.content import content_hash, read_table

TABLES = ("windows", "maps")


@pytest.fixture(scope="module")
def s3():
    with s3_server() as env:
        yield env


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("object_store_input")
    write_shards(folder, scenario_bytes, 4, 3)
    return folder


def _command(*args):
    return [sys.executable, "-m", "womd_tools.cli.main", *args, "progress=false"]


def _prep(shards, out, stages="[windows,maps]", *extra):
    args = ["stage=windows", f"+stages={stages}", f"input={shards}", f"out={out}", *extra]
    return subprocess.run(_command(*args), capture_output=True, text=True)


@pytest.fixture(scope="module")
def local(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("object_store_local")
    result = _prep(shards, out, "[windows,maps,cache]")
    assert result.returncode == 0, result.stderr
    return out


def _bucket_hashes(output: Output) -> tuple[str, ...]:
    return tuple(
        content_hash(
            read_table(output, t, committed_outputs(output, t)), ["scenario_id", "window_index"]
        )
        for t in TABLES
    )


def _uncommitted(output: Output) -> list[str]:
    return [f for t in TABLES for f in output.files(t) if f not in committed_outputs(output, t)]


def test_a_job_writes_its_tables_and_card_to_a_bucket_as_it_would_locally(s3, shards, local):
    out = f"{new_bucket()}/run"
    result = _prep(shards, out, "[windows,maps,card]", "executor=process", "executor.workers=2")
    assert result.returncode == 0, result.stderr
    output = Output.of(out)
    assert _bucket_hashes(output) == table_hashes(local)
    assert not _uncommitted(output)
    names = committed_outputs(output, "windows")
    assert names
    assert all(n.rsplit("-", 1)[1][:8].isalnum() for n in names)  # <shard>-<attempt>.parquet
    assert output.read_bytes("data_cards/dataset.md") is not None
    assert output.size("data_cards/dataset/av_speed.png")
    # the analyst's way in: polars over the committed files, splits as hive columns
    files = committed_files(out, "windows")
    assert all(f.startswith(out + "/windows/split=") for f in files)
    frame = pl.scan_parquet(files, hive_partitioning=True).select("split").collect()
    assert frame.height == read_table(local, "windows").num_rows
    assert set(frame["split"]) <= {"train", "test"}


def _wait_for_entry(output: Output, process: subprocess.Popen[str], timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if output.files("_manifest"):
            return
        if process.poll() is not None:
            pytest.fail(f"the job ended before its first shard: {process.stderr.read()}")
        time.sleep(0.05)
    pytest.fail("no shard finished in time")


def test_a_job_killed_in_a_bucket_reruns_to_the_local_contents(s3, shards, local):
    out = f"{new_bucket()}/run"
    output = Output.of(out)
    args = ["stage=windows", "+stages=[windows,maps]", f"input={shards}", f"out={out}"]
    args += ["executor=process", "executor.workers=2"]
    process = subprocess.Popen(
        _command(*args), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    _wait_for_entry(output, process)
    os.killpg(process.pid, signal.SIGKILL)
    process.communicate(timeout=30)
    assert process_group_gone(process.pid)
    # what a worker killed after its upload and before its commit leaves, and a user's file
    stray = "windows/split=train/training.tfrecord-00003-of-00004-0badf00d.parquet"
    output.write_bytes(stray, b"PAR1 an attempt that never committed")
    output.write_bytes("notes/README.txt", b"the user's own")
    assert output.read_bytes("_lock") is not None  # a killed job leaves its lock
    rerun = subprocess.run(_command(*args), capture_output=True, text=True)
    # the lock of a dead process on this host is taken over, as in a local folder
    assert rerun.returncode == 0, rerun.stderr
    assert _bucket_hashes(output) == table_hashes(local)
    assert not _uncommitted(output)
    assert output.read_bytes("notes/README.txt") == b"the user's own"
    assert output.read_bytes("_lock") is None


def test_the_cache_is_built_locally_from_the_bucket_tables(s3, shards, local, tmp_path):
    out = f"{new_bucket()}/run"
    assert _prep(shards, out).returncode == 0
    refused = _prep(shards, out, "[cache]")
    assert refused.returncode == 2
    assert f"stage=cache tables={out} out=<local folder>" in refused.stderr
    cache = subprocess.run(
        _command("stage=cache", f"tables={out}", f"input={shards}", f"out={tmp_path}"),
        capture_output=True,
        text=True,
    )
    assert cache.returncode == 0, cache.stderr
    assert cache_arrays(tmp_path) == cache_arrays(local)


def test_a_bucket_held_by_a_job_elsewhere_is_refused(s3, shards):
    out = f"{new_bucket()}/run"
    holder = b'{"pid": 1, "host": "another-machine", "lease": "theirs"}'
    Output.of(out).write_bytes("_lock", holder)
    result = _prep(shards, out)
    assert result.returncode == 1
    assert "another job holds the output (pid 1 on another-machine)" in result.stderr
    assert not Output.of(out).files("windows")
    assert Output.of(out).read_bytes("_lock") == holder


def test_a_file_uri_is_a_local_folder(shards, local, tmp_path):
    out = tmp_path / "by_uri"
    result = _prep(shards, out.as_uri())
    assert result.returncode == 0, result.stderr
    assert Output.of(out.as_uri()).renames
    assert table_hashes(out) == table_hashes(local)
    for entry in read_entries(out, "windows").values():  # fixed names, renamed into place
        assert all(name.endswith(f"/{entry.shard}.parquet") for name in entry.outputs)
