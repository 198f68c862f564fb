"""Hostile environment: a full disk, a read-only filesystem, an input deleted mid-job, a
corrupted or hand-edited manifest. Each ends with one clear line and leaves the output
correctly resumable: a rerun gives the contents of an uninterrupted run."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pyarrow.parquet as pq
import pytest

from tests.shards import table_hashes, temporaries, write_shards
from womd_tools.cli.main import main
from womd_tools.jobs import shard as shard_module

KEYS = ["scenario_id", "window_index"]
STAGES = "+stages=[windows,maps]"


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("env_input")
    write_shards(folder, scenario_bytes, 3, 2)
    return folder


def _args(shards, out):
    return ["stage=windows", STAGES, f"input={shards}", f"out={out}", "progress=false"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("env_reference")
    assert main(_args(shards, out)) == 0
    return table_hashes(out)


def _subprocess(shards, out, env):
    command = [sys.executable, "-m", "womd_tools.cli.main", *_args(shards, out)]
    return subprocess.run(command, capture_output=True, text=True, env={**os.environ, **env})


def _only_complete_files(out):
    for path in out.rglob("*.parquet"):
        if not path.name.startswith("."):
            pq.read_metadata(path)
    assert not temporaries(out), "a temporary was left behind"
    assert not (out / "_lock").exists(), "the lock was not released"


@pytest.mark.parametrize(
    ("fault", "message"),
    [
        ("parquet_row_group:3:ENOSPC", "No space left on device"),
        ("before_rename:4:ENOSPC", "No space left on device"),
        ("before_rename:1:EROFS", "Read-only file system"),
    ],
    ids=["disk-full-while-writing", "disk-full-before-rename", "read-only-filesystem"],
)
def test_write_failures_end_with_one_line_and_resume(shards, reference, tmp_path, fault, message):
    failed = _subprocess(shards, tmp_path, {"WOMD_PREP_OSERROR": fault})
    assert failed.returncode == 1, failed.stderr[-2000:]
    lines = [line for line in failed.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, failed.stderr
    assert message in lines[0]
    assert "rerun the same command to resume" in lines[0]
    _only_complete_files(tmp_path)
    resumed = _subprocess(shards, tmp_path, {})
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert table_hashes(tmp_path) == reference


def test_an_input_deleted_mid_job_ends_with_one_line_and_resumes(
    shards, reference, tmp_path, monkeypatch, capsys
):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for path in sorted(shards.iterdir()):
        (inputs / path.name).write_bytes(path.read_bytes())
    victim = sorted(inputs.iterdir())[-1]
    saved = victim.read_bytes()
    real = shard_module.read_scenarios

    def delete_the_last_shard_while_reading(path, **kwargs):
        if victim.exists():
            victim.unlink()
        return real(path, **kwargs)

    monkeypatch.setattr(shard_module, "read_scenarios", delete_the_last_shard_while_reading)
    out = tmp_path / "out"
    assert main(_args(inputs, out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert victim.name in err[0]
    _only_complete_files(out)
    monkeypatch.setattr(shard_module, "read_scenarios", real)
    victim.write_bytes(saved)
    assert main(_args(inputs, out)) == 0
    direct = tmp_path / "direct"
    assert main(_args(inputs, direct)) == 0
    assert table_hashes(out) == table_hashes(direct)
    assert table_hashes(out, ignore_source=True)[1] == reference[1]


def test_a_corrupted_manifest_entry_is_named_and_its_shard_redone_once_deleted(
    shards, reference, tmp_path, capsys
):
    out = tmp_path / "out"
    assert main(_args(shards, out)) == 0
    entry = sorted((out / "_manifest" / "windows").glob("*.json"))[0]
    entry.write_bytes(b'{"stage": "windows", "shard": ')  # truncated by a crashed editor
    capsys.readouterr()
    assert main(_args(shards, out)) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert entry.name in err[0]
    assert "manifest entry is corrupt" in err[0]
    entry.unlink()
    assert main(_args(shards, out)) == 0
    assert table_hashes(out) == reference


def test_a_hand_edited_manifest_entry_makes_its_shard_stale_and_redone(
    shards, reference, tmp_path, capsys
):
    out = tmp_path / "out"
    assert main(_args(shards, out)) == 0
    entry = sorted((out / "_manifest" / "windows").glob("*.json"))[0]
    raw = json.loads(entry.read_bytes())
    raw["input"]["size"] += 1  # no longer the file it describes
    entry.write_text(json.dumps(raw))
    capsys.readouterr()
    assert main(_args(shards, out)) == 0
    summary = capsys.readouterr().out
    assert "windows: 3 shards (1 run, 2 up to date)" in summary
    assert table_hashes(out) == reference
