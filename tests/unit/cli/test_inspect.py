from __future__ import annotations

import json
import subprocess
import sys

from womd_tools.cli.main import main
from womd_tools.io import TFRecordWriter


def test_inspect_json_reports_the_sample_readme_facts(scenario_path, capsys):
    assert main(["inspect", "--json", str(scenario_path)]) == 0
    (file,) = json.loads(capsys.readouterr().out)["files"]
    (record,) = file["records"]
    assert record["status"] == "ok"
    assert record["scenario_id"] == "637f20cafde22ff8"
    assert record["tracks"] == 83
    assert record["tracks_by_type"] == {
        "unset": 0,
        "vehicle": 70,
        "pedestrian": 10,
        "cyclist": 3,
        "other": 0,
    }
    assert (record["sdc_index"], record["steps"], record["map_features"]) == (82, 91, 301)
    assert record["signal_frames"] == 91


def test_inspect_reports_bad_records_and_goes_on(tmp_path, scenario_bytes, capsys):
    path = tmp_path / "mixed.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(b"\x08\x01not a scenario")
        writer.write(scenario_bytes)
    assert main(["inspect", str(path)]) == 1
    out = capsys.readouterr().out
    assert "2 records, 1 bad" in out
    assert "record 0 @ byte 0 (16 B): DecodeError: not a Scenario proto" in out
    assert "scenario 637f20cafde22ff8: 91 steps" in out


def test_console_script_help_and_usage_errors():
    script = [sys.executable, "-m", "womd_tools.cli.main"]
    ok = subprocess.run([*script, "--help"], capture_output=True, text=True, check=False)
    assert ok.returncode == 0
    assert "inspect PATH..." in ok.stdout
    bad = subprocess.run([*script, "frobnicate"], capture_output=True, text=True, check=False)
    assert bad.returncode == 2
    assert "unknown command 'frobnicate'" in bad.stderr
    missing = subprocess.run(
        [*script, "inspect", "/no/such.tfrecord"], capture_output=True, text=True, check=False
    )
    assert missing.returncode == 1
    assert "/no/such.tfrecord: no such file" in missing.stdout


def test_inspect_reads_folders_and_globs_as_the_stage_jobs_do(tmp_path, scenario_bytes, capsys):
    """One input rule for every verb (womd_tools/io/inputs.py): a folder is its TFRecord
    shards, a quoted glob its matching files, and a name matching nothing one line."""
    from womd_tools.io.inputs import expand_inputs

    for name in ("a.tfrecord-00000-of-00002", "a.tfrecord-00001-of-00002"):
        with TFRecordWriter(tmp_path / name) as writer:
            writer.write(scenario_bytes)
    (tmp_path / "notes.txt").write_text("not a shard")
    for spec in (str(tmp_path), str(tmp_path / "a.tfrecord-*")):
        assert main(["inspect", "--json", spec]) == 0
        files = json.loads(capsys.readouterr().out)["files"]
        assert [f["path"] for f in files] == expand_inputs((spec,))
        assert [f["num_records"] for f in files] == [1, 1]
    assert main(["inspect", str(tmp_path / "b.*")]) == 1
    assert capsys.readouterr().out.strip() == (
        f"input {tmp_path / 'b.*'}: no such file, or it matches no TFRecord files"
    )
