"""What schedulers and shells rely on: ``--version``, each verb's ``--help`` with its
settings and their defaults, the documented exit statuses, ``summary.json`` beside the
manifest, and ``files`` listing a table's committed files. (130 and 143, Ctrl-C and
SIGTERM, are tested with real signals in ``tests/faults``.)"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tests.shards import write_shards
from womd_tools import __version__
from womd_tools.cli.main import EXIT_STATUS, VERBS, main
from womd_tools.jobs.manifest import committed_files


def test_version_from_the_console_script():
    result = subprocess.run(
        [sys.executable, "-m", "womd_tools.cli.main", "--version"], capture_output=True, text=True
    )
    assert result.returncode == 0
    assert result.stdout == f"womd-prep {__version__}\n"


@pytest.mark.parametrize("verb", sorted(set(VERBS) - {"inspect", "interaction"}))
def test_every_verb_has_help_with_its_settings(verb, capsys):
    assert main([verb, "--help"]) == 0
    text = capsys.readouterr().out
    assert text.startswith(f"usage: womd-prep {VERBS[verb].synopsis}")
    assert EXIT_STATUS in text
    if VERBS[verb].config is not None:
        assert "??? = required" in text


def test_help_lists_defaults_and_what_a_job_sets(capsys):
    assert main(["stage=windows", "--help"]) == 0
    settings = capsys.readouterr().out.split("may take:\n", 1)[1].split("\n\n", 1)[0]
    rows = {line.split()[0]: line.split()[1:] for line in settings.splitlines()}
    assert rows["windows.stride"] == ["10", "[1,", "199]"]  # the default and the range
    assert rows["out"] == ["???"]
    assert main(["job=synth_small", "--help"]) == 0
    assert "outputs/synth_small" in capsys.readouterr().out  # the job's out=
    assert main(["synth", "-h"]) == 0
    assert "num_scenarios" in capsys.readouterr().out


@pytest.mark.parametrize("verb", ["inspect", "interaction"])
def test_flag_verbs_print_their_parsers_help(verb):
    result = subprocess.run(
        [sys.executable, "-m", "womd_tools.cli.main", verb, "--help"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0
    assert f"womd-prep {verb}" in result.stdout


@pytest.fixture
def inputs(tmp_path, scenario_bytes):
    folder = tmp_path / "in"
    write_shards(folder, scenario_bytes, 2, 2, corrupt=1)
    return folder


def _job(inputs, out, *extra):
    return main(["stage=windows", f"input={inputs}", f"out={out}", "progress=false", *extra])


def test_exit_statuses_and_the_summary_a_scheduler_reads(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    assert _job(inputs, out, "max_error_share=0.5") == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == 0
    assert summary["tool"] == f"womd-prep {__version__}"
    (windows,) = summary["stages"]
    assert (windows["stage"], windows["shards"], windows["run"]) == ("windows", 2, 2)
    assert (windows["records"], windows["bad_records"]) == (4, 1)
    # 1: more bad records than allowed (the shards are done; the summary says it failed)
    assert _job(inputs, out, "max_error_share=0.1") == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["exit_status"] == 1
    assert summary["stages"][0]["run"] == 0
    # 2: a usage error, before any work; the last summary stays the last job's
    assert _job(inputs, out, "windows.stride=zero") == 2
    assert _job(inputs, out, "no_such_setting=1") == 2
    assert main(["frobnicate"]) == 2
    assert json.loads((out / "summary.json").read_text())["exit_status"] == 1
    # 1: input that is not there
    assert _job(tmp_path / "nothing", tmp_path / "out2") == 1
    err = capsys.readouterr().err
    assert "no such file" in err


def test_files_lists_the_committed_files_of_a_table(inputs, tmp_path, capsys):
    out = tmp_path / "out"
    assert _job(inputs, out, "max_error_share=0.5") == 0
    capsys.readouterr()
    assert main(["files", f"out={out}"]) == 0
    listed = capsys.readouterr().out.split()
    assert listed == committed_files(out, "windows")
    assert len(listed) >= 2
    assert main(["files", f"out={out}", "split=test"]) == 0
    assert all("/split=test/" in f for f in capsys.readouterr().out.split())
    assert main(["files", f"out={out}", "stage=maps"]) == 1  # no maps stage was run
    assert main(["files", f"out={out}", "colour=red"]) == 2
