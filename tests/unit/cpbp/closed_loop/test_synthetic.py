"""Closed loop in the reactive world, checked against truths the drivers do not compute:
the planted driver's own choice distribution at the states a planner visits, a driver
that brakes whatever happens, and scenes placed by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpbp.closed_loop.drivers import AlwaysBrake, Oracle, PlannerDriver
from cpbp.closed_loop.loop import LoopConfig
from cpbp.closed_loop.metrics import collision_steps
from cpbp.closed_loop.metrics import synthetic_metrics as run_metrics
from cpbp.closed_loop.synthetic import PlantedDriver, run_synthetic
from cpbp.planning.predictors import CTRVPredictor
from womd_tools.cache.window import WindowSettings
from womd_tools.maps.context import MapConfig
from womd_tools.synth.world import WorldConfig
from womd_tools.windows.extract import WindowConfig

WORLD = WorldConfig()
SHORT = LoopConfig(duration_s=3.0)
SEED = 5
SETTINGS = WindowSettings(WindowConfig(), MapConfig())  # conf/prep.yaml's


def _runs(driver, layout, loop=SHORT, settings=SETTINGS):
    return run_synthetic(
        driver, layout=layout, index=0, seed=SEED, settings=settings, world=WORLD, loop=loop
    )


@pytest.fixture(scope="module")
def planted():
    return {layout: _runs(PlantedDriver(), layout) for layout in WORLD.layouts}


def test_the_planted_cost_with_the_world_rollouts_reproduces_the_planted_driver(planted):
    """The planner (its proposals from the cache window the prep pipeline makes of the
    world, the world's rollouts under each, the planted weights at the world's choice
    temperature) against the planted driver's distribution at every state it visits.
    Measured (seed 5, scenario 0 of each layout, 3 s; world formats 4 and 5 alike): KL
    0.000 on all four, ADE 0.01-0.72 m; CTRV predictions instead give KL 6.45 and 1.90 on
    straight and merge."""
    weights = WORLD.weight_vector / WORLD.temperature
    for layout, reference in planted.items():
        loop = _runs(PlannerDriver(weights, Oracle()), layout)
        metrics = run_metrics(loop, reference)
        assert metrics["kl"] < 0.1, (layout, metrics)
        assert metrics["ade_run"] < 1.0, (layout, metrics)
        assert metrics["collision"] == 0.0, layout
    for layout in ("straight", "merge"):  # the bound tells an observation model apart
        loop = _runs(PlannerDriver(weights, CTRVPredictor()), layout)
        assert run_metrics(loop, planted[layout])["kl"] > 1.0, layout


def test_the_window_offers_the_lane_changes_the_world_offers():
    """At every decision the planner's proposals exist exactly where the world's do: the
    maps stage offers a lane change only where a neighbour lane lies beside the AV across
    a line that is not solid. At the intersection starts of seed 5 it once offered 20
    proposals where the world had 10: the arms' lanes, which the world lets nobody leave,
    were parted by broken lines (23 of 96 decisions over 3 scenarios x 4 layouts, 8 s)."""
    weights = WORLD.weight_vector / WORLD.temperature
    for index in (0, 1):
        loop = run_synthetic(
            PlannerDriver(weights, Oracle()), layout="intersection", index=index, seed=SEED,
            settings=SETTINGS, world=WORLD, loop=LoopConfig(duration_s=3.0),
        )  # fmt: skip
        assert loop.decisions
        for d in loop.decisions:
            np.testing.assert_array_equal(d.valid, d.planted_valid, err_msg=f"{index} {d.step}")


def test_a_driver_that_always_brakes_stands_still_and_is_flagged(planted):
    loop = _runs(AlwaysBrake(), "straight", LoopConfig(duration_s=10.0))
    reference = _runs(PlantedDriver(), "straight", LoopConfig(duration_s=10.0))
    braked, drove = run_metrics(loop, reference), run_metrics(reference, reference)
    last = slice(loop.end_step - 20, loop.end_step + 1)
    # each second it replans a stop over the proposals' 5 s: the speed halves every second
    assert np.linalg.norm(np.diff(loop.xy[0, last], axis=0), axis=-1).sum() < 1.0
    assert braked["stalled"] == 1.0
    assert drove["stalled"] == 0.0
    assert braked["progress_m"] < drove["progress_m"] - 20
    assert braked["cost_gap"] > 0  # the planted driver would not have stopped


def test_collisions_are_counted_on_hand_placed_scenes_and_only_there(planted):
    loop = planted["straight"]
    apart = dataclasses.replace(loop, xy=loop.xy.copy())
    apart.xy[1:] += 1000.0  # everybody far away
    assert collision_steps(apart) == 0
    driven = slice(loop.start_step, loop.end_step + 1)
    on_top = dataclasses.replace(apart, xy=apart.xy.copy(), valid=loop.valid.copy())
    on_top.xy[1, driven] = loop.xy[0, driven] + np.array([2.0, 0.0])  # inside the AV's box
    on_top.valid[1, driven] = True
    assert collision_steps(on_top) > 0
    assert run_metrics(on_top, None)["collision"] == 1.0


def test_a_red_line_is_counted_when_the_front_passes_it_and_not_before(planted):
    loop = planted["straight"]
    start, h = loop.start_step, loop.heading[0, loop.start_step]
    ahead = np.array([np.cos(h), np.sin(h)])
    moved = float(np.linalg.norm(loop.xy[0, start + 1] - loop.xy[0, start]))
    assert moved > 0.2
    front = float(loop.scene.drivers.length[0]) / 2
    crossed = dataclasses.replace(
        loop, stop_lines={start: loop.xy[0, start] + ahead * (front + moved / 2)}
    )
    assert run_metrics(crossed, None)["red_crossings"] == 1.0
    far = dataclasses.replace(
        loop, stop_lines={start: loop.xy[0, start] + ahead * (front + 2 * moved)}
    )
    assert run_metrics(far, None)["red_crossings"] == 0.0


def test_the_report_writes_its_table_and_animation(tmp_path, synth_cache):
    """Every driver, every ranker among them (fitted on the fixture's cache), in the table;
    the GIF drawn."""
    import json

    from omegaconf import OmegaConf

    from cpbp.closed_loop.report import REFERENCE, closed_loop_report
    from womd_tools.configs import conf_dir

    weights = tmp_path / "weights.json"
    weights.write_text(json.dumps(WORLD.weights))
    report = OmegaConf.load(conf_dir() / "report" / "closed_loop.yaml")
    report.update(
        {"weights": str(weights), "layouts": ["straight"], "scenarios": 1, "duration_s": 2.0,
         "workers": 1, "animate": ["straight"], "seed": SEED, "fit_windows": 64}
    )  # fmt: skip
    data = OmegaConf.load(conf_dir() / "data" / "synth_small.yaml")
    data.root = str(synth_cache)
    data.prepare = "job=the-cache-is-made-by-the-fixture"
    cfg = OmegaConf.create({"report": report, "out": str(tmp_path / "page"), "data": data})
    text = closed_loop_report(cfg).read_text()
    drivers = (REFERENCE, "oracle + planted cost", "ctrv + learned cost", "always brake")
    rankers = ("maxent", "maxmargin", "manual", "IDM + MOBIL", "NN classifier", "NN regressor")
    for driver in (*drivers, *(f"{name} + oracle" for name in rankers)):
        assert f"| {driver} | " in text, driver
    assert "![closed_loop_straight.gif](closed_loop_straight.gif)" in text
    from PIL import Image

    with Image.open(tmp_path / "page" / "closed_loop_straight.gif") as gif:
        assert gif.n_frames >= 5


def test_drivers_names_the_rows_that_run_and_refuses_others():
    from cpbp.closed_loop.report import REFERENCE
    from cpbp.closed_loop.roster import chosen
    from womd_tools.errors import ConfigError

    every = {REFERENCE: 0, "oracle + learned cost": 1, "cmp + learned cost": 2}
    assert chosen(every, None, REFERENCE) == every
    assert list(chosen(every, ["cmp + learned cost"], REFERENCE)) == [
        REFERENCE,
        "cmp + learned cost",
    ]
    with pytest.raises(ConfigError, match=r"no such drivers \['cmp'\]"):
        chosen(every, ["cmp"], REFERENCE)
    with pytest.raises(ConfigError, match="name at least one driver"):
        chosen(every, [], REFERENCE)


@pytest.mark.slow
def test_the_networks_drive_as_rows_of_their_own(tmp_path, synth_cache):
    """Both CMP checkpoints of ``report.networks`` (trained for a few real steps) drive,
    ``report.drivers`` leaves every other row out but the reference, and the GIF is drawn
    with the first row kept."""
    import json

    from omegaconf import OmegaConf

    from cpbp.closed_loop.report import REFERENCE, closed_loop_report
    from tests.networks import smoke_checkpoint
    from womd_tools.configs import conf_dir

    checkpoints = {
        kind: smoke_checkpoint(synth_cache, tmp_path / fusion, fusion)
        for kind, fusion in (("cmp", "early"), ("noncond", "none"))
    }
    weights = tmp_path / "weights.json"
    weights.write_text(json.dumps(WORLD.weights))
    report = OmegaConf.load(conf_dir() / "report" / "closed_loop.yaml")
    rows = ["cmp + learned cost", "noncond + learned cost"]
    report.update(
        {"weights": str(weights), "layouts": ["straight"], "scenarios": 1, "duration_s": 2.0,
         "workers": 1, "animate": ["straight"], "seed": SEED, "rankers": [],
         "networks": checkpoints, "drivers": rows}
    )  # fmt: skip
    data = OmegaConf.load(conf_dir() / "data" / "synth_small.yaml")
    data.root = str(synth_cache)
    data.prepare = "job=the-cache-is-made-by-the-fixture"
    cfg = OmegaConf.create({"report": report, "out": str(tmp_path / "page"), "data": data})
    table = [
        line.split(" | ")[0][2:]
        for line in closed_loop_report(cfg).read_text().splitlines()
        if line.startswith("| ") and not line.startswith("| driver")
    ]
    assert table == [REFERENCE, *rows]
    # drawn beside the first row kept, where the oracle planner is not among them
    assert (tmp_path / "page" / "closed_loop_straight.gif").stat().st_size > 0
