"""nuPlan's judgments of a logged-scene run, each on a hand-built scene whose answer is known
without the code under test: whose fault a collision is, the AV's box on the drivable
surface, the time to collision (cpbp/closed_loop/fault.py)."""

from __future__ import annotations

import numpy as np
import pytest

from cpbp.closed_loop.drivers import AlwaysBrake
from cpbp.closed_loop.fault import (
    Collision,
    at_fault,
    collision_kind,
    time_to_collision,
)
from cpbp.closed_loop.logs import replay
from cpbp.closed_loop.loop import LoopConfig
from cpbp.closed_loop.metrics import replay_metrics
from tests.unit.cpbp.closed_loop.test_logs import (
    AV_SPEED,
    SETTINGS,
    START,
    _log,
    _moved,
    hand_scene,
)
from womd_tools.timing import STEP_S

CAR = np.array([4.5, 2.0])


def _agent(x, y=0.0, heading=0.0, speed=AV_SPEED):
    return (np.array([x, y]), heading, CAR, speed)


def test_collision_kinds_as_nuplan_tells_them():
    av = _agent(0.0)
    assert collision_kind(_agent(0.0, speed=0.0), _agent(4.0)) == Collision.STOPPED_EGO
    assert collision_kind(av, _agent(4.0, speed=0.0)) == Collision.STOPPED_TRACK
    assert collision_kind(av, _agent(4.0, speed=5.0)) == Collision.ACTIVE_FRONT  # its bumper
    assert collision_kind(av, _agent(-4.0)) == Collision.ACTIVE_REAR  # from behind
    # alongside, a metre back: its box reaches the AV's side, not its bumper
    assert collision_kind(av, _agent(-1.0, y=1.9)) == Collision.ACTIVE_LATERAL
    # the other's corner in the AV's front left only: still its bumper
    assert collision_kind(av, _agent(4.2, y=1.8, heading=0.3)) == Collision.ACTIVE_FRONT
    assert at_fault(Collision.ACTIVE_FRONT, in_one_lane=True)
    assert at_fault(Collision.STOPPED_TRACK, in_one_lane=True)
    assert not at_fault(Collision.ACTIVE_REAR, in_one_lane=False)
    assert not at_fault(Collision.STOPPED_EGO, in_one_lane=False)
    assert at_fault(Collision.ACTIVE_LATERAL, in_one_lane=False)  # changing lanes
    assert not at_fault(Collision.ACTIVE_LATERAL, in_one_lane=True)


def test_an_av_that_brakes_is_rear_ended_by_the_replayed_log_and_is_not_at_fault():
    scene = hand_scene(others=[(-15.0, 0.0, AV_SPEED)])
    run = replay(scene, START, AlwaysBrake(), SETTINGS, LoopConfig(duration_s=6.0), "log")
    m = replay_metrics(run, run)
    assert m["overlap"] == 1.0
    assert m["rear_ended"] == 1.0
    assert m["at_fault"] == m["at_fault_collisions"] == 0.0


def test_driving_into_a_stopped_or_slower_car_is_the_avs_fault():
    stopped = _log(hand_scene(others=[(START * STEP_S * AV_SPEED + 30.0, 0.0, 0.0)]))
    assert replay_metrics(stopped, stopped)["at_fault_collisions"] == 1.0  # one agent, once
    slower = _log(hand_scene(others=[(START * STEP_S * AV_SPEED + 10.0, 0.0, 5.0)]))
    m = replay_metrics(slower, slower)
    assert m["at_fault"] == 1.0
    assert m["ttc_short"] == 1.0  # it closed on it within the bound before the contact


def test_a_side_contact_is_the_avs_fault_only_while_it_straddles_lanes():
    beside = _log(hand_scene(others=[(-1.0, 3.4, AV_SPEED)]))  # alongside, 3.4 m left
    assert replay_metrics(beside, beside)["overlap"] == 0.0
    drifting = _moved(beside, dy=1.5)  # the AV 1.5 m off its lane's centre: astride two
    assert replay_metrics(drifting, beside)["at_fault"] == 1.0
    pushed = _log(hand_scene(others=[(-1.0, 1.9, AV_SPEED)]))  # in its lane, the other not
    assert replay_metrics(pushed, pushed)["overlap"] == 1.0
    assert replay_metrics(pushed, pushed)["at_fault"] == 0.0


def test_the_avs_box_not_its_centre_must_stay_inside_the_road_edges():
    run = _log(hand_scene())  # a lane on y = 0, road edges at y = +-3; a 2 m wide AV
    assert replay_metrics(_moved(run, dy=1.9), run)["off_drivable"] == 0.0  # corners at 2.9
    aside = replay_metrics(_moved(run, dy=2.3), run)  # its centre inside the edge...
    assert aside["edge_crossings"] == 0.0
    assert aside["off_drivable"] == 1.0  # ...its left corners 0.3 m beyond it
    assert replay_metrics(_moved(run, dy=-2.5), run)["off_drivable"] == 1.0


def test_time_to_collision_carries_both_on_at_constant_velocity():
    # 10 m between centres, 4.5 m boxes: 5.5 m to close at 5 m/s
    assert time_to_collision(_agent(0.0), _split([_agent(10.0, speed=5.0)])) == pytest.approx(1.1)
    assert time_to_collision(_agent(0.0), _split([_agent(10.0)])) == float("inf")  # same speed
    assert time_to_collision(_agent(0.0), _split([_agent(-10.0, speed=20.0)])) == float("inf")
    assert time_to_collision(_agent(0.0, speed=0.0), _split([_agent(10.0, speed=0.0)])) == float(
        "inf"
    )


def _split(agents):
    xy, heading, size, speed = zip(*agents, strict=True)
    return np.stack(xy), np.array(heading), np.stack(size), np.array(speed)
