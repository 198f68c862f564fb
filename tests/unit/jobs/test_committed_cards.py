"""The committed data cards cannot go stale: each is regenerated here from its job, as
``make demo`` runs it (in a fresh folder), and must be what ``data_cards/`` holds. A card
that differs fails with the command that refreshes it (``make cards``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from womd_tools.cli.main import main

REPO = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize(
    ("job", "out", "dataset"),
    [
        ("synth_small", "outputs/synth_small", "synth_small"),
        ("sample", "outputs/sample", "womd_samples"),
    ],
)
def test_a_committed_card_is_what_its_job_writes(
    job, out, dataset, tmp_path, monkeypatch, scenario_path
):
    monkeypatch.chdir(tmp_path)  # the jobs' paths are relative to where they run
    monkeypatch.setenv("WOMD_SAMPLES_DIR", str(scenario_path.parent))
    assert main([f"job={job}", "progress=false"]) == 0
    made, committed = tmp_path / out / "data_cards", REPO / "data_cards"
    stale = f"data_cards/{dataset}.md is stale: run `make cards` and commit it"
    assert (made / f"{dataset}.md").read_text() == (committed / f"{dataset}.md").read_text(), stale
    pictures = sorted(p.name for p in (made / dataset).glob("*.png"))
    assert pictures == sorted(p.name for p in (committed / dataset).glob("*.png")), stale
    assert not (tmp_path / "data_cards").exists()  # the job writes nothing beside its outputs
