"""Outside in: what a careless user or a hostile environment does to a real ``womd-prep``
process, each found once as a defect (issue 16) and held here. Signals go to the real CLI
process (and its process group); damaged outputs are damaged on disk; settings are given
as a user types them."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest

from tests.shards import prep_contents, process_group_gone, table_hashes, temporaries, write_shards
from womd_tools.cache.store import CacheError, CacheSplit, cache_dir
from womd_tools.cli.main import main
from womd_tools.errors import ConfigError
from womd_tools.io.atomic import temporary_name
from womd_tools.jobs.compose import compose
from womd_tools.jobs.lock import LeaseLost, check_output_folder
from womd_tools.jobs.manifest import InputIdentity, read_entries, shard_key
from womd_tools.jobs.shard import ShardTask, run_shard

STAGES = "+stages=[windows,maps,cache]"


def _args(inputs, out, *extra):
    return ["stage=windows", STAGES, f"input={inputs}", f"out={out}", "progress=false", *extra]


def _command(inputs, out, *extra):
    return [sys.executable, "-m", "womd_tools.cli.main", *_args(inputs, out, *extra)]


def _run(inputs, out, *extra, env=None):
    return subprocess.run(
        _command(inputs, out, *extra),
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
    )


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("outside_in_input")
    write_shards(folder, scenario_bytes, 6, 3)
    return folder


@pytest.fixture(scope="module")
def reference(tmp_path_factory, shards):
    out = tmp_path_factory.mktemp("outside_in_reference")
    assert main(_args(shards, out)) == 0
    return prep_contents(out)


# --- settings -------------------------------------------------------------------------

BAD_SETTINGS = [
    ("force=no", "force must be true or false, got 'no'"),
    ("force=off", "force must be true or false"),
    ("verify=1", "verify must be true or false"),
    ("windows.stride=1.5", "windows.stride must be a whole number, got 1.5"),
    ("windows.num_agents=2.9", "windows.num_agents must be a whole number"),
    ("max_error_share=abc", "max_error_share must be a finite number"),
    ("max_error_share=2", "max_error_share must be in [0, 1]"),
    ("executor.workers=abc", "executor.workers must be a whole number"),
    ("max_record_bytes=-1", "max_record_bytes must be in [1, 1073741824]"),
    ("maps.max_crosswalks=0", "maps.max_crosswalks must be in [1, 32]"),
    ("maps.crosswalk_points=0", "maps.crosswalk_points must be in [3, 256]"),
    ("maps.routes.spacing_m=0.001", "maps.routes.spacing_m must be in [0.1"),
    ("parquet.row_group_size=0", "parquet.row_group_size must be in [1, 1000000]"),
    ("parquet.row_group_size=-1", "parquet.row_group_size must be in [1, 1000000]"),
    ("parquet.compression=bogus", "parquet.compression must be one of"),
    ("parquet.compression_level=99", "parquet.compression_level must be in [1, 22]"),
]


@pytest.mark.parametrize(("override", "message"), BAD_SETTINGS, ids=[o for o, _ in BAD_SETTINGS])
def test_an_invalid_setting_is_one_line_before_any_work(
    shards, tmp_path, capsys, override, message
):
    out = tmp_path / "out"
    assert main(_args(shards, out, override)) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert message in lines[0]
    assert not out.exists(), "work started before the settings were checked"


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("num_scenarios=2.5", "num_scenarios must be a whole number"),
        ("force=yes", "force must be true or false"),
        ("traffic.cyclists=0.5", "cyclists must be a whole number"),
        ("rules.gap_s=abc", "rules.gap_s must be a finite number"),
    ],
)
def test_synth_settings_are_strict_too(tmp_path, capsys, override, message):
    out = tmp_path / "world"
    assert main(["synth", f"out={out}", "progress=false", override]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    assert message in lines[0]
    assert not out.exists()


@pytest.mark.parametrize("name", ["..", "../../etc", "a/b", ".hidden", ""])
def test_split_names_are_not_paths(shards, tmp_path, name):
    """Split names become folders (``split=<name>``); a job file or a config can give any."""
    settings = compose(_args(shards, tmp_path)[:1] + _args(shards, tmp_path)[2:])
    with pytest.raises(ConfigError, match="split name"):
        dataclasses.replace(settings, split_fractions={"train": 0.5, name: 0.5})


def test_synth_refuses_a_system_folder_too(capsys):
    assert main(["synth", "out=/etc", "num_scenarios=1", "progress=false"]) == 1
    assert "refusing to write into /etc" in capsys.readouterr().err


@pytest.mark.parametrize("out", ["/", "/etc", "/usr", "~"])
def test_system_folders_are_refused_as_output(shards, out):
    folder = Path(out).expanduser()
    with pytest.raises(Exception, match="refusing to write into"):
        check_output_folder(folder)


def test_parquet_settings_are_in_the_config_hash(shards, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(_args(shards, out)) == 0
    assert main(_args(shards, out, "parquet.compression=snappy")) == 1
    assert "config hash" in capsys.readouterr().err
    assert main(_args(shards, out, "parquet.compression=snappy", "force=true")) == 0
    codec = pq.ParquetFile(next((out / "windows").rglob("*.parquet"))).metadata
    assert codec.row_group(0).column(0).compression == "SNAPPY"


def test_concurrent_write_probes_never_collide(tmp_path):
    errors: list[BaseException] = []

    def probe():
        for _ in range(50):
            try:
                check_output_folder(tmp_path)
            except BaseException as err:
                errors.append(err)

    threads = [threading.Thread(target=probe) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert not temporaries(tmp_path)


# --- inputs and temporaries ------------------------------------------------------------


def test_own_temporaries_only_are_removed_and_never_read_as_inputs(
    shards, reference, tmp_path, scenario_bytes
):
    inputs = tmp_path / "in"
    inputs.mkdir()
    for shard in sorted(shards.iterdir()):
        (inputs / shard.name).write_bytes(shard.read_bytes())
    # A killed synth run's shard temporary and sidecars beside the shards.
    leftover = temporary_name(inputs / "training.tfrecord-00000-of-00006")
    leftover.write_bytes((inputs / "training.tfrecord-00000-of-00006").read_bytes())
    (inputs / "training.tfrecord-00000-of-00006.json").write_text("{}")
    (inputs / "training.tfrecord-00000-of-00006.md5").write_text("0" * 32)
    out = tmp_path / "out"
    user_file = out / "windows" / ".tmp-build" / "main.c"
    user_file.parent.mkdir(parents=True)
    user_file.write_text("int main(void) { return 0; }\n")
    ours = temporary_name(out / "windows" / "split=train" / "x.parquet")
    ours.parent.mkdir(parents=True)
    ours.write_bytes(b"partial")
    assert main(_args(inputs, out)) == 0
    assert user_file.read_text().startswith("int main"), "a user's file was deleted"
    assert not ours.exists(), "a killed job's temporary was left"
    assert table_hashes(out, ("windows", "maps"), ignore_source=True) == table_hashes(
        _reference_copy(tmp_path, shards), ("windows", "maps"), ignore_source=True
    )
    entries = read_entries(out, "windows")
    assert len(entries) == 6, sorted(entries)


def _reference_copy(tmp_path, shards):
    out = tmp_path / "reference"
    assert main(_args(shards, out)) == 0
    return out


def test_the_same_file_under_two_names_is_read_once(shards, tmp_path, capsys):
    inputs = tmp_path / "in"
    inputs.mkdir()
    first = sorted(shards.iterdir())[0]
    (inputs / "a.tfrecord").symlink_to(first)
    (inputs / "b.tfrecord").symlink_to(first)
    assert main(_args(inputs, tmp_path / "out")) == 0
    captured = capsys.readouterr()
    assert "is the same file as" in captured.err
    assert len(read_entries(tmp_path / "out", "windows")) == 1


def test_names_that_differ_only_in_unsafe_characters_get_distinct_keys():
    assert shard_key("/x/é.tfrecord") != shard_key("/x/ü.tfrecord")
    assert shard_key("/x/training.tfrecord-00000-of-00001") == "training.tfrecord-00000-of-00001"


def test_a_glob_over_the_output_folder_runs_twice(shards, tmp_path):
    folder = tmp_path / "dir"
    folder.mkdir()
    for shard in sorted(shards.iterdir())[:2]:
        (folder / shard.name).write_bytes(shard.read_bytes())
    for _ in range(2):
        assert main(["stage=windows", f"input={folder}/*", f"out={folder}", "progress=false"]) == 0


def test_an_analysts_glob_never_reads_a_killed_jobs_temporary(shards, reference, tmp_path):
    killed = _run(shards, tmp_path, env={"WOMD_PREP_CRASH": "before_rename:3"})
    assert killed.returncode == -9
    assert temporaries(tmp_path), "the kill left no temporary to test against"
    # Complete files only: a rerun's result equals what the glob reads, row for row.
    partial = pl.scan_parquet(str(tmp_path / "windows" / "**" / "*.parquet")).collect()
    assert _run(shards, tmp_path).returncode == 0
    whole = pl.scan_parquet(str(tmp_path / "windows" / "**" / "*.parquet")).collect()
    assert whole.height == pl.scan_parquet(str(tmp_path / "windows/**/*.parquet")).collect().height
    assert partial.height <= whole.height
    assert whole.select(["scenario_id", "window_index"]).is_duplicated().sum() == 0


# --- damaged outputs -------------------------------------------------------------------


def _first(out, table):
    return sorted((out / table).rglob("*.parquet"))[0]


@pytest.mark.parametrize("damage", ["deleted", "truncated", "bit-flipped"])
def test_a_damaged_table_is_redone_with_one_line(shards, reference, tmp_path, damage, capsys):
    assert main(_args(shards, tmp_path)) == 0
    victim = _first(tmp_path, "windows")
    data = victim.read_bytes()
    if damage == "deleted":
        victim.unlink()
    elif damage == "truncated":
        victim.write_bytes(data[: len(data) // 2])
    else:
        flipped = bytearray(data)
        flipped[len(data) // 2] ^= 0x10
        victim.write_bytes(bytes(flipped))
    capsys.readouterr()
    verify = ["verify=true"] if damage == "bit-flipped" else []
    assert main(_args(shards, tmp_path, *verify)) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "redoing" in line]
    assert len(lines) == 1, lines
    assert victim.name in lines[0]
    assert prep_contents(tmp_path) == reference


def test_a_same_size_bit_flip_needs_verify(shards, tmp_path, capsys):
    """The cheap check is sizes only (one stat per file); ``verify=true`` reads checksums."""
    assert main(_args(shards, tmp_path)) == 0
    victim = _first(tmp_path, "maps")
    flipped = bytearray(victim.read_bytes())
    flipped[100] ^= 0x01
    victim.write_bytes(bytes(flipped))
    capsys.readouterr()
    assert main(_args(shards, tmp_path)) == 0
    assert "redoing" not in capsys.readouterr().err
    assert main(_args(shards, tmp_path, "verify=true")) == 0
    assert "another checksum" in capsys.readouterr().err


def test_the_cache_stage_refuses_a_damaged_upstream_table(shards, tmp_path, capsys):
    assert main(_args(shards, tmp_path)) == 0
    _first(tmp_path, "windows").unlink()
    assert main(["stage=cache", f"input={shards}", f"out={tmp_path}", "force=true"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "is missing; rerun stage=windows" in err[0]


def test_a_truncated_cache_array_is_redone_and_named_by_the_loader(
    shards, reference, tmp_path, capsys
):
    assert main(_args(shards, tmp_path)) == 0
    victim = sorted((tmp_path / "cache").rglob("route_points.npy"))[0]
    victim.write_bytes(victim.read_bytes()[:1000])
    with pytest.raises(CacheError, match=str(victim)):
        CacheSplit(cache_dir(tmp_path), victim.parent.parent.name.removeprefix("split="))
    capsys.readouterr()
    assert main(_args(shards, tmp_path)) == 0
    assert "route_points.npy" in capsys.readouterr().err
    assert prep_contents(tmp_path) == reference


# --- bad compressed shards -------------------------------------------------------------


def test_bad_gzip_shards_are_quarantined_and_the_job_goes_on(shards, tmp_path, capsys):
    import gzip

    inputs = tmp_path / "in"
    inputs.mkdir()
    names = sorted(shards.iterdir())
    for shard in names:
        (inputs / f"{shard.name}.gz").write_bytes(gzip.compress(shard.read_bytes()))
    broken = inputs / f"{names[0].name}.gz"
    broken.write_bytes(broken.read_bytes()[:-400])  # truncated
    flipped = bytearray((inputs / f"{names[1].name}.gz").read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF  # corrupt
    (inputs / f"{names[1].name}.gz").write_bytes(bytes(flipped))
    out = tmp_path / "out"
    assert main(_args(inputs, out, "max_error_share=0.9")) == 0
    quarantine = pl.read_parquet(out / "quarantine" / "*.parquet")
    by_file = dict(zip(quarantine["source_path"], quarantine["error_type"], strict=True))
    assert {Path(p).name for p in by_file} == {f"{names[0].name}.gz", f"{names[1].name}.gz"}
    assert by_file[str(broken)] == "CompressionError"
    # A flipped byte breaks inflation, or inflates to bytes whose record CRC fails.
    assert set(by_file.values()) <= {"CompressionError", "DataCrcError", "LengthCrcError"}
    assert len(read_entries(out, "windows")) == 6  # every shard finished, the bad ones too
    result = subprocess.run(
        [sys.executable, "-m", "womd_tools.cli.main", "inspect", str(broken)],
        capture_output=True,
        text=True,
    )
    assert "CompressionError" in result.stdout, result.stdout + result.stderr


# --- workers and leases ----------------------------------------------------------------


def test_a_worker_whose_job_lost_the_lock_never_commits(shards, tmp_path):
    settings = compose(_args(shards, tmp_path)[:1] + _args(shards, tmp_path)[2:])
    out = settings.out.local
    out.mkdir(parents=True, exist_ok=True)
    (out / "_lock").write_text(json.dumps({"pid": 1, "lease": "another job"}))
    path = str(sorted(shards.iterdir())[0])
    task = ShardTask(
        stages=("windows",),
        input=InputIdentity.of(path),
        shard=shard_key(path),
        settings=settings,
        lease="this job",
    )
    with pytest.raises(LeaseLost):
        run_shard(task)
    assert not read_entries(out, "windows")
    assert not temporaries(out)


def _wait_for_first_entry(out, process, timeout=60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if list((out / "_manifest").rglob("*.json")):
            return
        if process.poll() is not None:
            pytest.fail(f"the job ended before its first shard: {process.stderr.read()}")
        time.sleep(0.02)
    pytest.fail("no shard finished in time")


@pytest.mark.parametrize(
    ("sig", "status", "word"),
    [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")],
    ids=["ctrl-c", "sigterm"],
)
def test_a_signal_ends_with_one_line_and_the_rerun_resumes(
    shards, reference, tmp_path, sig, status, word
):
    process = subprocess.Popen(
        _command(shards, tmp_path, "executor=process", "executor.workers=2"),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    _wait_for_first_entry(tmp_path, process)
    os.killpg(process.pid, sig)  # as a terminal's Ctrl-C reaches the whole group
    _, err = process.communicate(timeout=60)
    assert process.returncode == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert word in lines[0]
    assert "rerun the same command to resume" in lines[0]
    assert process_group_gone(process.pid), "a worker outlived the job"
    assert not (tmp_path / "_lock").exists()
    assert not temporaries(tmp_path)
    assert _run(shards, tmp_path).returncode == 0
    assert prep_contents(tmp_path) == reference


def test_workers_die_with_a_killed_parent(shards, tmp_path):
    process = subprocess.Popen(
        _command(shards, tmp_path, "executor=process", "executor.workers=2"),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    _wait_for_first_entry(tmp_path, process)
    process.kill()
    process.wait()
    assert process_group_gone(process.pid), "workers kept running after their parent was killed"
    entries = {p.name for p in (tmp_path / "_manifest").rglob("*.json")}
    time.sleep(1.0)
    assert {p.name for p in (tmp_path / "_manifest").rglob("*.json")} == entries


def test_a_lane_of_absurd_size_is_refused_not_processed(tmp_path, scenario_bytes):
    from womd_tools.io import TFRecordWriter
    from womd_tools.scenario.protos import scenario_pb2

    message = scenario_pb2().Scenario.FromString(scenario_bytes)
    lane = next(f for f in message.map_features if f.WhichOneof("feature_data") == "lane")
    first = lane.lane.polyline[0]
    xs = first.x + np.arange(300_000) * 0.5
    del lane.lane.polyline[:]
    for x in xs.tolist():
        lane.lane.polyline.add(x=x, y=first.y, z=first.z)
    inputs = tmp_path / "in"
    inputs.mkdir()
    with TFRecordWriter(inputs / "big.tfrecord") as writer:
        writer.write(message.SerializeToString())
    out = tmp_path / "out"
    assert main(["stage=windows", f"input={inputs}", f"out={out}", "progress=false"]) == 1
    problem = pl.read_parquet(out / "quarantine" / "*.parquet")["problem"][0]
    assert "300000 points, above the bound of 250000" in problem
