"""The reaction headroom: the two rankings of a decision against hand-made costs, the
bootstrap against a known difference, and on a real world the invariant that makes the
logged ranking the oracle's (the chosen proposal's logged features are its own)."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from womd_tools.behaviour.features import maxent_probabilities
from womd_tools.cli.main import main
from womd_tools.errors import InputError
from womd_tools.synth import headroom
from womd_tools.synth.files import DECISIONS_FILE, WORLD_FILE


def test_a_reaction_the_logged_futures_miss_drops_the_draw_out_of_their_top_three():
    own = np.array([1.0, 2.0, 3.0, 4.0, 9.0])
    # Against the chosen proposal's rollout proposal 3 looks cheapest (nobody reacted to
    # it), which pushes the chosen proposal 2 to fourth place.
    logged = np.array([1.0, 2.0, 3.0, 0.5, 0.7])
    valid = np.ones(5, bool)
    hits, masses, same = headroom.rank(np.stack([own, logged]), valid, choice=2, temperature=0.5)
    assert hits == [True, False]
    truth = maxent_probabilities(own[None] / 0.5, valid[None])[0]
    assert masses == pytest.approx([truth[[0, 1, 2]].sum(), truth[[3, 4, 0]].sum()])
    assert same == [True, False]


def test_invalid_proposals_never_rank_and_temperature_zero_is_the_cheapest():
    own = np.array([0.0, 1.0, 2.0, 3.0])
    valid = np.array([False, True, True, True])
    hits, masses, same = headroom.rank(np.stack([own, own[::-1]]), valid, choice=1, temperature=0)
    assert hits == [True, True]  # three valid proposals: all of them are the top three
    assert masses == [1.0, 1.0]
    assert same == [True, False]


def test_the_interval_covers_a_known_difference_and_excludes_none():
    rng = np.random.default_rng(3)
    scenario = np.repeat(np.arange(80), 10)
    world = np.ones(800, bool)
    logged = rng.random(800) < 0.8  # the truth: 20 points of headroom
    reference = rng.random(800) < 0.5  # and 50
    hit = np.stack([world, logged, reference], 1)
    rankings = headroom.Rankings(
        scenario=scenario,
        layout=np.array(["straight"] * 800, dtype=object),
        hit=hit,
        mass=hit.astype(float),
        same_cheapest=np.ones((800, 3), bool),
    )
    row = headroom.report(rankings)[0]
    for lead, truth in ((row.hit_over_logged, 0.2), (row.hit_over_reference, 0.5)):
        _, low, high = lead
        assert low < truth < high
        assert high - low < 0.15
    assert row.mass_over_reference == row.hit_over_reference
    assert row.decisions == 800
    assert row.scenarios == 80


def test_on_a_real_world_the_chosen_proposals_logged_features_are_its_own(synth_cache):
    """What makes the logged ranking the oracle's: against the chosen proposal's rollout the
    chosen proposal has the features it was drawn by, and the others differ where somebody
    reacted to them."""
    table = pq.read_table(synth_cache / "world" / DECISIONS_FILE).to_pylist()
    differing = 0
    for row in table:
        own = np.array(row["features"])
        for column, proposal in (
            ("features_logged", "choice"),
            ("features_reference", "reference"),
        ):
            other = np.array(row[column])
            assert np.allclose(own[row[proposal]], other[row[proposal]])
            assert np.array_equal(own[:, :4], other[:, :4])  # the AV's own motion alike
        differing += not np.allclose(own, row["features_logged"])
    assert differing > 0
    rows = headroom.report(headroom.Rankings.read(synth_cache / "world"))
    assert rows[0].group == "all"
    # scenario i has layout i % 4: three scenarios, three layouts
    layouts = ["curved", "intersection", "straight"]
    assert [r.group for r in rows[1:]] == [f"layout {name}" for name in layouts]
    world_hit, logged_hit, reference_hit = rows[0].hit
    assert rows[0].hit_over_logged[0] == pytest.approx(world_hit - logged_hit)
    assert rows[0].hit_over_reference[0] == pytest.approx(world_hit - reference_hit)


def test_the_interaction_command_reports_the_headroom(synth_cache, capsys):
    assert main(["interaction", str(synth_cache / "world")]) == 0
    out = capsys.readouterr().out
    assert "reaction headroom" in out
    assert "| all | " in out.split("reaction headroom", 1)[1]
    assert main(["interaction", str(synth_cache / "world"), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["headroom"][0]["group"] == "all"
    assert doc["reactions"][0]["group"] == "all"


def test_a_world_without_logged_features_is_refused_by_name(synth_cache, tmp_path):
    old = tmp_path / "old_world"
    old.mkdir()
    shutil.copy(synth_cache / "world" / WORLD_FILE, old / WORLD_FILE)
    table = pq.read_table(synth_cache / "world" / DECISIONS_FILE)
    pq.write_table(table.drop_columns(["features_logged"]), old / DECISIONS_FILE)
    with pytest.raises(InputError, match=r"no features_logged \(") as err:
        headroom.Rankings.read(old)
    assert DECISIONS_FILE in str(err.value)
