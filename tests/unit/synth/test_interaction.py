"""How the world's agents react to the AV: pedestrians who wait for a gap, the explained-share
statistic against a truth it was not computed from, and the interaction command."""

from __future__ import annotations

import numpy as np
import pytest

from womd_tools.cli.main import main
from womd_tools.synth import pedestrians
from womd_tools.synth.config import Rules
from womd_tools.synth.interaction import Reactions, explained_share, report
from womd_tools.synth.scene import _road
from womd_tools.synth.state import State
from womd_tools.synth.traffic import Drivers


def _one_vehicle(table, lane_position: int, s: float, v: np.ndarray) -> tuple[State, Drivers]:
    """``len(v)`` worlds of one vehicle at arc ``s`` of the first route through a lane."""
    route = int(np.flatnonzero(~np.isnan(table.offset[:, lane_position]))[0])
    m = len(v)
    at = float(table.offset[route, lane_position]) + s

    def full(value: float) -> np.ndarray:
        return np.full((m, 1), value)

    state = State(
        active=np.ones((m, 1), bool),
        route=np.full((m, 1), route),
        s=full(at),
        v=v[:, None],
        d=full(0.0),
        d_rate=full(0.0),
        change_start=full(0.0),
        change_age=full(np.inf),
        accel=full(0.0),
    )
    one = np.ones(1)
    drivers = Drivers(
        4.5 * one, 1.9 * one, one, one, 2 * one, 1.5 * one, 2 * one, one < 0, 3 * one,
        0.3 * one, 1.5 * one, one > 0,
    )  # fmt: skip
    return state, drivers


def test_a_pedestrian_crosses_before_a_vehicle_that_stops_and_waits_for_one_that_comes():
    road, table = _road("straight")
    crossings = pedestrians.Crossings.of(road, table)
    _, start, end, _ = road.walkways[0]
    # The lane the pedestrian steps onto first.
    e = int(np.argmin(np.linalg.norm(crossings.point - start, axis=-1)))
    walkers = pedestrians.Walkers(
        start=start[None],
        end=end[None],
        speed=np.array([1.4]),
        wants_at=np.array([0.0]),
        arrives_at=np.array([-1.0]),
        linger_s=np.array([2.0]),
        walkway=crossings.walkway[[e]],
    )
    # Two worlds: the vehicle 20 m before the crosswalk at 12 m/s (due in 1.3 s) or at rest.
    arc_before = float(crossings.arc[e]) - 20.0 - 2.25
    traffic, drivers = _one_vehicle(
        table, int(crossings.lane[e]), arc_before, np.array([12.0, 0.0])
    )
    rules = Rules()
    state = pedestrians.initial_state(walkers).tile(2)
    state = pedestrians.step(walkers, state, traffic, drivers, table, crossings, rules, 0.0, 0.1)
    started = np.isfinite(state.started_at[:, 0])
    assert started.tolist() == [False, True]
    # Vehicles yield to the one on the crossing, not to the one waiting for them.
    blocked = pedestrians.blocked(walkers, state, crossings, rules)
    assert not blocked[0].any()
    assert blocked[1, e]
    # Having waited longer than pedestrian_max_wait_s, it goes when the vehicle can stop.
    patient = pedestrians.initial_state(walkers).tile(2)
    late = rules.pedestrian_max_wait_s + 1.0
    fast_far, _ = _one_vehicle(
        table, int(crossings.lane[e]), arc_before - 30.0, np.array([12.0, 12.0])
    )
    patient = pedestrians.step(
        walkers, patient, fast_far, drivers, table, crossings, rules, late, 0.1
    )
    assert np.isfinite(patient.started_at).all()


def _synthetic_reactions(rng, plan_sd: float, situation_sd: float, n: int = 4000) -> Reactions:
    """Residuals whose plan part has variance plan_sd^2 per axis and situation part
    situation_sd^2 per axis: the explained share is plan / (plan + situation)."""
    situation = rng.normal(0, situation_sd, (n, 2))
    plans = rng.normal(0, plan_sd, (n, 12, 2))  # 12 equally likely plans per agent-decision
    residual = situation + plans.mean(axis=1)
    variance = ((plans - plans.mean(axis=1, keepdims=True)) ** 2).sum(-1).mean(axis=1)
    span = np.linalg.norm(plans[:, :, None] - plans[:, None], axis=-1).max(axis=(1, 2))
    return Reactions(
        scenario=np.arange(n) // 40,
        layout=np.array(["straight"] * n),
        kind=np.ones(n, np.int64),
        residual=residual,
        variance=variance,
        span=span,
        residual_any=residual,
        variance_any=variance,
    )


@pytest.mark.parametrize(("plan_sd", "situation_sd"), [(1.0, 3.0), (2.0, 2.0), (0.5, 0.1)])
def test_explained_share_recovers_the_plan_part_of_the_variance(plan_sd, situation_sd):
    reactions = _synthetic_reactions(np.random.default_rng(0), plan_sd, situation_sd)
    # The mean of 12 plans keeps a twelfth of their variance on the situation's side.
    within = plan_sd**2 * 11 / 12
    truth = within / (plan_sd**2 + situation_sd**2)
    share = explained_share(reactions.variance, reactions.residual)
    assert share == pytest.approx(truth, rel=0.08)
    overall = report(reactions)[0][2]
    assert overall.share_interval[0] <= share <= overall.share_interval[1]


def test_interaction_command_prints_the_table_and_refuses_other_folders(
    synth_cache, tmp_path, capsys
):
    assert main(["interaction", str(synth_cache / "world")]) == 0
    out = capsys.readouterr().out
    assert "| all | all |" in out
    assert "| all | interacting |" in out
    assert main(["interaction", str(tmp_path)]) == 1
    assert "no world.json" in capsys.readouterr().err
