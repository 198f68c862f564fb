"""Closed loop on logged scenes: each metric on scenes built by hand, where the answer is
known without the code under test; the IDM agents against playback; the replay's window
against the cache's; drivers and the report on the real WOMD samples."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpbp.closed_loop.drivers import AlwaysBrake, Oracle, PlannerDriver
from cpbp.closed_loop.logs import replay
from cpbp.closed_loop.loop import LoopConfig, window_now
from cpbp.closed_loop.metrics import (
    AMBER,
    RED,
    edge_crossings,
    off_lanes,
    replay_metrics,
    stop_crossings,
)
from cpbp.planning.rankers import ManualCost
from womd_tools.cache.window import WindowSettings, build_windows
from womd_tools.maps.context import MapConfig
from womd_tools.scenario.enums import LaneType, ObjectType, SignalState
from womd_tools.scenario.types import (
    Lanes,
    MapFeatures,
    Polylines,
    Ragged,
    Scenario,
    SignalStates,
    StopSigns,
    Tracks,
)
from womd_tools.timing import STEP_S
from womd_tools.windows.extract import WindowConfig

SETTINGS = WindowSettings(WindowConfig(), MapConfig())  # conf/prep.yaml's
STEPS = 91
START = 19
AV_SPEED = 10.0


def _ragged(lists, width, dtype):
    return Ragged.from_lists([np.asarray(x) for x in lists], (width,) if width else (), dtype)


def _polylines(lines):
    pts = [np.c_[line, np.zeros(len(line))] for line in lines]
    return Polylines(np.arange(len(lines), dtype=np.int64), np.zeros(len(lines), np.int8),
                     _ragged(pts, 3, np.float64))  # fmt: skip


def hand_scene(others=(), stop_x=None, state=SignalState.STOP):
    """A straight road along +x: one lane on y = 0 from x = -50 to 400, road edges at
    y = -3 and y = +3; the AV (track 0) drives along the lane at 10 m/s from x = 0; each
    of ``others`` is ``(x0, y0, speed)`` driving along +x; a signal on the lane with its
    stop point at ``stop_x`` in ``state`` at every step."""
    lane = np.c_[np.arange(-50.0, 400.0, 1.0), np.zeros(450)]
    t = np.arange(STEPS) * STEP_S
    starts = [(0.0, 0.0, AV_SPEED), *others]
    a = len(starts)
    x = np.array([x0 + v * t for x0, _, v in starts])
    y = np.array([np.full(STEPS, y0) for _, y0, _ in starts])
    vx = np.array([np.full(STEPS, v) for *_, v in starts], np.float32)
    tracks = Tracks(
        ids=np.arange(a, dtype=np.int64), types=np.full(a, ObjectType.VEHICLE, np.int8),
        x=x, y=y, z=np.zeros((a, STEPS)),
        length=np.full((a, STEPS), 4.5, np.float32), width=np.full((a, STEPS), 2.0, np.float32),
        height=np.full((a, STEPS), 1.6, np.float32), heading=np.zeros((a, STEPS), np.float32),
        vx=vx, vy=np.zeros((a, STEPS), np.float32), valid=np.ones((a, STEPS), bool),
    )  # fmt: skip
    empty = _ragged([[]], 0, np.int64)
    lanes = Lanes(
        ids=np.array([7], np.int64), types=np.array([LaneType.SURFACE_STREET], np.int8),
        speed_limit_mps=np.array([15.0], np.float32), interpolating=np.zeros(1, bool),
        polylines=_ragged([np.c_[lane, np.zeros(len(lane))]], 3, np.float64),
        entry_lanes=empty, exit_lanes=empty,
        left_neighbors=_ragged([np.zeros((0, 5))], 5, np.int64),
        right_neighbors=_ragged([np.zeros((0, 5))], 5, np.int64),
        left_boundaries=_ragged([np.zeros((0, 4))], 4, np.int64),
        right_boundaries=_ragged([np.zeros((0, 4))], 4, np.int64),
    )  # fmt: skip
    road_map = MapFeatures(
        lanes=lanes,
        road_lines=_polylines([]),
        road_edges=_polylines([np.c_[lane[:, 0], np.full(450, y0)] for y0 in (-3.0, 3.0)]),
        stop_signs=StopSigns(np.zeros(0, np.int64), np.zeros((0, 3)), _ragged([], 0, np.int64)),
        crosswalks=_polylines([]),
        speed_bumps=_polylines([]),
        driveways=_polylines([]),
    )
    signalled = stop_x is not None
    signals = SignalStates(
        lane_ids=np.array([7] if signalled else [], np.int64),
        states=np.full((STEPS, int(signalled)), state, np.int8),
        stop_points=np.array([[stop_x, 0.0, 0.0]] if signalled else np.zeros((0, 3))),
        observed=np.ones((STEPS, int(signalled)), bool),
    )
    return Scenario(
        scenario_id="hand", timestamps_s=t, current_index=10, sdc_index=0, tracks=tracks,
        map=road_map, signals=signals, tracks_to_predict=np.zeros(0, np.int64),
        prediction_difficulty=np.zeros(0, np.int8), objects_of_interest=np.zeros(0, np.int64),
    )  # fmt: skip


def _log(scene, duration_s=5.0, agents="log"):
    return replay(scene, START, None, SETTINGS, LoopConfig(duration_s=duration_s), agents)


def _moved(run, dx=0.0, dy=0.0, speed_scale=1.0):
    """The run with the AV's driven steps shifted (a hand-made driven trajectory)."""
    out = dataclasses.replace(run, xy=run.xy.copy(), speed=run.speed.copy())
    driven = slice(run.start_step + 1, run.end_step + 1)
    out.xy[0, driven] += [dx, dy]
    if speed_scale != 1.0:
        k = np.arange(1, run.end_step - run.start_step + 1)
        out.xy[0, driven, 0] = run.xy[0, run.start_step, 0] + speed_scale * AV_SPEED * k * STEP_S
        out.speed[0, driven] = speed_scale * AV_SPEED
    return out


def test_the_log_itself_is_the_reference_and_scores_clean():
    run = _log(hand_scene(others=[(20.0, 0.0, AV_SPEED)]))
    m = replay_metrics(run, run)
    assert (run.start_step, run.end_step) == (START, START + 50)
    assert m["overlap"] == m["off_lanes"] == m["edge_crossings"] == m["red_crossings"] == 0.0
    assert m["at_fault"] == m["off_drivable"] == m["amber_crossings"] == m["ttc_short"] == 0.0
    assert m["progress_m"] == pytest.approx(50.0)
    assert m["progress_ratio"] == pytest.approx(1.0)
    assert m["ade_run"] == m["fde_run"] == 0.0
    assert m["max_accel"] == pytest.approx(0.0, abs=1e-9)


def overlap_steps(run):
    return replay_metrics(run, run)["overlap_steps"]


def test_boxes_overlap_only_when_they_touch():
    # 4.5 m boxes: centres 4.0 m apart along the lane overlap, 5.0 m apart do not
    assert overlap_steps(_log(hand_scene(others=[(4.0, 0.0, AV_SPEED)]))) == 50
    assert overlap_steps(_log(hand_scene(others=[(5.0, 0.0, AV_SPEED)]))) == 0
    # 2 m wide: side by side 1.9 m apart overlap, 2.1 m apart do not
    assert overlap_steps(_log(hand_scene(others=[(0.0, 1.9, AV_SPEED)]))) == 50
    assert overlap_steps(_log(hand_scene(others=[(0.0, 2.1, AV_SPEED)]))) == 0
    # a stopped car 30 m ahead (x = 49), driven through: centres closer than 4.5 m at
    # x = 45 .. 53, nine steps
    hit = overlap_steps(_log(hand_scene(others=[(START * STEP_S * AV_SPEED + 30.0, 0.0, 0.0)])))
    assert hit == 9


def test_off_lanes_and_road_edges_from_where_the_av_drove():
    run = _log(hand_scene())
    assert off_lanes(run) == 0.0
    assert off_lanes(_moved(run, dy=1.9)) == 0.0  # within half a 4 m lane
    assert off_lanes(_moved(run, dy=2.5)) == 1.0
    assert edge_crossings(run) == 0
    assert edge_crossings(_moved(run, dy=3.5)) == 1  # jumped across the y = 3 edge
    assert edge_crossings(_moved(run, dy=-7.0)) == 1


def test_progress_against_the_log():
    run = _log(hand_scene())
    half = replay_metrics(_moved(run, speed_scale=0.5), run)
    assert half["progress_ratio"] == pytest.approx(0.5, abs=0.01)
    assert half["fde_run"] == pytest.approx(25.0, abs=0.01)
    aside = replay_metrics(_moved(run, dy=1.0), run)
    assert aside["ade_run"] == pytest.approx(1.0)
    assert aside["progress_ratio"] == pytest.approx(1.0)


def test_comfort_from_a_known_speed_profile():
    """2 m/s^2 for 2 s from 5 m/s, then constant, on a circle of 50 m radius at the end."""
    from cpbp.closed_loop.metrics import comfort

    t = np.arange(41) * STEP_S
    speed = np.where(t <= 2.0, 5.0 + 2.0 * t, 9.0)
    turning = t > 2.0
    heading = np.cumsum(np.where(turning, speed * STEP_S / 50.0, 0.0))  # yaw rate v / r
    xy = np.c_[np.cumsum(speed * STEP_S), np.zeros(41)]
    m = comfort(xy, speed, heading)
    assert m["max_accel"] == pytest.approx(2.0)
    assert m["max_jerk"] == pytest.approx(2.0 / STEP_S)  # the one step where it stops accelerating
    assert m["max_lateral_accel"] == pytest.approx(9.0**2 / 50.0, rel=0.01)
    assert m["stalled"] == 0.0


def test_a_red_stop_point_counts_once_when_the_front_passes_it_and_amber_apart():
    # from x = 19 the AV drives to x = 69: a stop point at x = 50 is passed, at 90 not
    assert stop_crossings(_log(hand_scene(stop_x=50.0)), RED) == 1
    amber = _log(hand_scene(stop_x=50.0, state=SignalState.CAUTION))
    assert (stop_crossings(amber, RED), stop_crossings(amber, AMBER)) == (0, 1)
    assert stop_crossings(_log(hand_scene(stop_x=50.0, state=SignalState.GO)), RED + AMBER) == 0
    assert stop_crossings(_log(hand_scene(stop_x=90.0)), RED) == 0
    assert stop_crossings(_log(hand_scene(stop_x=10.0)), RED) == 0  # behind the start


def test_idm_agents_stop_behind_an_av_that_brakes_where_playback_runs_into_it():
    """A follower 15 m behind at the AV's speed: replayed from its log it drives through an
    AV that brakes to a stop; driven by IDM along its logged path it stops behind it."""
    scene = hand_scene(others=[(-15.0, 0.0, AV_SPEED)])
    loop = LoopConfig(duration_s=6.0)
    playback = replay(scene, START, AlwaysBrake(), SETTINGS, loop, agents="log")
    idm = replay(scene, START, AlwaysBrake(), SETTINGS, loop, agents="idm")
    assert playback.speed[0, playback.end_step] < 1.0  # the AV stopped
    assert overlap_steps(playback) > 0
    assert overlap_steps(idm) == 0
    follower = idm.speed[1, START : idm.end_step + 1]
    assert np.all(np.diff(follower) <= 1e-9)  # it only ever brakes behind a braking AV
    assert follower[-1] < 3.0
    gap = idm.xy[0, idm.end_step, 0] - idm.xy[1, idm.end_step, 0]
    assert 4.5 < gap < 15.0


@pytest.fixture(scope="module")
def sample(scenario_bytes):
    from womd_tools.scenario import scenario_from_bytes

    return scenario_from_bytes(scenario_bytes)


def test_the_replays_first_window_is_the_caches_but_for_the_avs_future(sample):
    """At the start step nothing has been driven: the window the driver sees is the one the
    cache holds of that step, except the AV's future (its mission, not its log)."""
    reference = replay(sample, START, None, SETTINGS)
    seen = window_now(reference, START).batch
    cached = build_windows(sample, SETTINGS, at=[START]).arrays
    for name in ("agent_history", "agent_history_valid", "agent_type", "agent_valid",
                 "agent_size", "crosswalks", "crosswalks_valid"):  # fmt: skip
        np.testing.assert_array_equal(seen[name].numpy(), cached[name], err_msg=name)
    np.testing.assert_array_equal(
        seen["agent_future"][0, 1:].numpy(), cached["agent_future"][0, 1:]
    )


def test_the_planner_drives_a_real_scene(sample):
    loop = LoopConfig(duration_s=3.0, replan_s=1.0)
    reference = replay(sample, START, None, SETTINGS, loop)
    driven = replay(sample, START, PlannerDriver(ManualCost().weights, Oracle()), SETTINGS, loop)
    assert [d.step for d in driven.decisions] == [START, START + 10, START + 20]
    av = driven.av
    assert driven.driven[av, START + 1 : START + 31].all()
    assert driven.driven.sum() == 30  # playback: nobody else is driven
    for choice in driven.decisions:  # the AV travels its chosen proposal from where it is
        t = choice.step
        speed = choice.proposals.speed[0, choice.choice, :10]
        steps = np.linalg.norm(np.diff(driven.xy[av, t : t + 11], axis=0), axis=-1)
        assert np.all(steps <= speed * STEP_S + 1e-9)  # no jump onto the proposal's start
        local = choice.proposals.xy[0, choice.choice, 9]
        x0, y0 = driven.xy[av, t]
        h = driven.heading[av, t]
        planned = [x0 + np.cos(h) * local[0] - np.sin(h) * local[1],
                   y0 + np.sin(h) * local[0] + np.cos(h) * local[1]]  # fmt: skip
        assert np.linalg.norm(driven.xy[av, t + 10] - planned) < 0.5
    metrics = replay_metrics(driven, reference)
    # no progress ratio where the log stands; no time to collision where none is in reach
    assert all(np.isfinite(v) or k in ("progress_ratio", "ttc_s") for k, v in metrics.items())


def test_the_report_replays_the_prepared_samples(
    tmp_path, synth_cache, scenario_path, example_path
):
    """``report.world=logs`` on the prepared samples: every window of the test split a
    start, every driver a row (the rankers fitted on a synthetic cache), the GIF drawn."""
    import json

    from omegaconf import OmegaConf

    from cpbp.closed_loop.report import LOG, closed_loop_report
    from womd_tools.cli.main import main
    from womd_tools.configs import conf_dir
    from womd_tools.synth.world import WorldConfig

    prepared = tmp_path / "sample"
    job = ["job=sample", f"input=[{scenario_path},{example_path}]", f"out={prepared}",
           f"card.dir={tmp_path}/cards", "progress=false"]  # fmt: skip
    assert main(job) == 0
    weights = tmp_path / "weights.json"
    weights.write_text(json.dumps(WorldConfig().weights))
    fit = OmegaConf.to_container(OmegaConf.load(conf_dir() / "data" / "synth_small.yaml"))
    fit |= {"root": str(synth_cache), "decisions": f"{synth_cache}/world/av_decisions.parquet"}
    report = OmegaConf.load(conf_dir() / "report" / "closed_loop.yaml")
    report.update(
        {"world": "logs", "weights": str(weights), "duration_s": 2.0, "workers": 1,
         "fit_windows": 64, "rankers": ["manual", "idm_mobil"], "fit_data": fit}
    )  # fmt: skip
    data = OmegaConf.load(conf_dir() / "data" / "sample.yaml")
    data.root = str(prepared)
    cfg = OmegaConf.create({"report": report, "out": str(tmp_path / "page"), "data": data})
    text = closed_loop_report(cfg).read_text()
    assert "6 starts: the windows of split test" in text
    for driver in (LOG, "oracle + learned cost", "ctrv + learned cost", "manual + oracle",
                   "IDM + MOBIL + oracle", "always brake"):  # fmt: skip
        assert f"| {driver} | " in text, driver
    from PIL import Image

    with Image.open(tmp_path / "page" / "closed_loop_logs.gif") as gif:
        assert gif.n_frames >= 5


def test_an_av_waiting_at_the_light_that_keeps_waiting_keeps_its_pose(sample):
    """The Scenario sample's AV stands at step 19; braking, it stays where it is and as it
    is turned (the proposals start a fraction of a metre ahead, on the route, and a
    standing proposal's heading is ill-defined). It creeps 0.37 m in 3 s: the stop
    proposal starts from the logged acceleration's noise."""
    assert sample.tracks.vx[sample.sdc_index, START] ** 2 < 0.01
    run = replay(sample, START, AlwaysBrake(), SETTINGS, LoopConfig(duration_s=3.0))
    av = run.av
    driven = slice(START, START + 31)
    assert np.linalg.norm(run.xy[av, driven] - run.xy[av, START], axis=-1).max() < 0.5
    assert np.abs(run.heading[av, driven] - run.heading[av, START]).max() < 0.05


def test_an_av_standing_at_a_red_stop_line_stays_behind_it(sample):
    """The Scenario sample's AV stands 1 m before its lane's stop point with the arrow red
    (the log stands 8 s): an AV that brakes keeps standing. When the standstill's speed
    noise was taken as motion, even the stopping proposal crept forward, over the line."""
    loop = LoopConfig(duration_s=8.0)
    braking = replay(sample, START, AlwaysBrake(), SETTINGS, loop)
    av = braking.av
    assert braking.speed[av, START] < 0.2
    assert stop_crossings(braking, RED) == 0
    assert np.linalg.norm(braking.xy[av, braking.end_step] - braking.xy[av, START]) < 0.5
    planner = replay(sample, START, PlannerDriver(ManualCost().weights, Oracle()), SETTINGS, loop)
    assert stop_crossings(planner, RED) == 0
