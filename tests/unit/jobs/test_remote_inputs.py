"""Inputs as pyarrow.fs URIs go through the same code path as a bucket would (tested with
the local filesystem's ``file://`` URIs): a folder, a glob, and reruns that skip."""

from __future__ import annotations

import pytest

from tests.shards import table_hashes, write_shards
from womd_tools.cli.main import main
from womd_tools.jobs.manifest import read_entries
from womd_tools.tables.content import read_table

KEYS = ["scenario_id", "window_index"]


@pytest.fixture(scope="module")
def shards(tmp_path_factory, scenario_bytes):
    folder = tmp_path_factory.mktemp("uri_input")
    write_shards(folder, scenario_bytes, 3, 2)
    return folder


@pytest.mark.parametrize("form", ["folder", "glob"])
def test_uri_inputs_give_the_contents_of_local_paths(shards, tmp_path, form):
    local, remote = tmp_path / "local", tmp_path / "remote"
    uri = f"file://{shards}" if form == "folder" else f"file://{shards}/training.tfrecord-*"
    assert main(["stage=windows", f"input={shards}", f"out={local}", "progress=false"]) == 0
    assert main(["stage=windows", f"input={uri}", f"out={remote}", "progress=false"]) == 0
    assert table_hashes(local, ("windows",), ignore_source=True) == table_hashes(
        remote, ("windows",), ignore_source=True
    )
    sources = set(read_table(remote, "windows").column("source_path").to_pylist())
    assert len(sources) == 3
    assert all(s.startswith(f"file://{shards}/training.tfrecord-") for s in sources)
    entries = read_entries(remote, "windows")
    assert all(e.input.path.startswith("file://") and e.input.size > 0 for e in entries.values())
    # A rerun finds every shard done by its URI identity.
    assert main(["stage=windows", f"input={uri}", f"out={remote}", "progress=false"]) == 0
    assert read_entries(remote, "windows") == entries


def test_a_uri_that_matches_nothing_stops_the_job(tmp_path, capsys):
    uri = f"file://{tmp_path}/nothing-*"
    assert main(["stage=windows", f"input={uri}", f"out={tmp_path / 'out'}"]) == 1
    assert "matches no TFRecord files" in capsys.readouterr().err
