"""The explorer pages: what they show is computed from the tables and the planner, and each
opens in a real headless Chromium from disk, with no console error, its slider's callback
running (a ``#N`` link sets it), and something drawn."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpbp.data.cache import CacheSplit
from cpbp.evaluation.explore import cost_table, planning_page, proposal_order
from cpbp.planning.planner import Planner
from cpbp.planning.predictors import CTRVPredictor
from cpbp.planning.rankers import load_weights
from tests.browser import pixels_of, screenshot
from womd_tools.behaviour.features import feature_names
from womd_tools.cache.store import cache_dir
from womd_tools.cli.main import main
from womd_tools.errors import InputError
from womd_tools.explore import AV_COLOUR, TYPE_COLOURS, explorer_data
from womd_tools.io.output import Output
from womd_tools.scenario.enums import ObjectType
from womd_tools.tables.content import read_table


def test_every_window_is_in_the_page_with_its_agents_and_routes(synth_cache):
    windows = read_table(synth_cache, "windows")
    layers, labels, infos, centres = explorer_data(Output.of(synth_cache), max_windows=500)
    assert len(labels) == windows.num_rows == len(infos) == len(centres)
    av_boxes = [
        w
        for w, name in zip(layers.boxes["window"], layers.boxes["label"], strict=True)
        if name == "AV"
    ]
    assert sorted(av_boxes, key=int) == [str(w) for w in range(len(labels))]
    assert set(layers.routes["window"]) | set(layers.reference["window"])
    # a window's AV box sits where its history ends, the view around it
    first = layers.boxes["label"].index("AV")
    assert (layers.boxes["x"][first], layers.boxes["y"][first]) == pytest.approx(
        centres[0], abs=0.01
    )


def test_a_named_window_comes_first_and_an_unknown_one_is_refused(synth_cache):
    windows = read_table(synth_cache, "windows")
    scenario_id = windows["scenario_id"][5].as_py()
    index = windows["window_index"][5].as_py()
    _, labels, _, _ = explorer_data(
        Output.of(synth_cache), window=(scenario_id, index), max_windows=3
    )
    assert labels[0] == f"{scenario_id}:{index}"
    assert len(labels) == 3
    with pytest.raises(InputError, match="no such window"):
        explorer_data(Output.of(synth_cache), window=("nope", 0))


def test_the_explore_command_page_opens_in_chromium(synth_cache, tmp_path):
    page = tmp_path / "explore.html"
    assert main(["explore", f"out={synth_cache}", f"html={page}", "max_windows=8"]) == 0
    _, labels, _, _ = explorer_data(Output.of(synth_cache), max_windows=8)
    shot = screenshot(f"{page.as_uri()}#3", tmp_path / "explore.png")
    assert not shot.errors, shot.errors
    assert f"womd-explore: window {labels[3]}" in shot.console  # the slider's callback ran
    assert pixels_of(shot.png, AV_COLOUR) > 100  # the AV's history and reference route
    assert pixels_of(shot.png, TYPE_COLOURS[ObjectType.VEHICLE]) > 500  # other vehicles


@pytest.fixture(scope="module")
def planned(synth_cache):
    weights = np.linspace(-0.5, 2.0, len(feature_names()))
    window = CacheSplit(cache_dir(synth_cache), "test").batch([0])
    return window, Planner(weights, CTRVPredictor()).plan(window), weights


def test_the_cost_table_is_feature_times_weight_and_gives_the_probabilities(planned):
    _, plan, weights = planned
    order = proposal_order(plan)
    table = cost_table(plan, weights, order)
    assert table["probability"] == sorted(table["probability"], reverse=True)
    parts = np.array([table[name] for name in feature_names()]).T  # (rows, 7)
    np.testing.assert_allclose(parts.sum(axis=1), table["cost"], atol=1e-9)
    # max-ent: P proportional to exp(-cost) over the valid proposals, from the table alone
    cost = np.array(table["cost"])
    expected = np.exp(-(cost - cost.min()))
    np.testing.assert_allclose(table["probability"], expected / expected.sum(), rtol=1e-6)
    assert set(table["lateral"]) <= {"keep", "left", "right"}


def test_the_planning_page_opens_in_chromium(planned, tmp_path):
    window, plan, weights = planned
    page = tmp_path / "plan.html"
    page.write_text(planning_page(window, plan, weights, "test window 0"))
    shot = screenshot(f"{page.as_uri()}#2", tmp_path / "plan.png", size=(1300, 1300))
    assert not shot.errors, shot.errors
    m = proposal_order(plan)[2]
    assert any(
        line.startswith(f"womd-explore: proposal #3: proposal {m},") for line in shot.console
    )
    assert pixels_of(shot.png, "#ff00aa") > 50  # the proposal the link picked
    assert pixels_of(shot.png, "#59a14f") > 50  # the predictions under it


def test_weights_files_are_checked(tmp_path):
    good = tmp_path / "weights.json"
    good.write_text(json.dumps({name: float(i) for i, name in enumerate(feature_names())}))
    assert load_weights(good).tolist() == list(range(len(feature_names())))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"speed": 1.0}))
    with pytest.raises(InputError, match="expected one weight for each of"):
        load_weights(bad)
