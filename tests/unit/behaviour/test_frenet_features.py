"""Property tests of the behaviour generator and hand-built scenes for the features."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from womd_tools.behaviour.features import FeatureConfig, Plans, Traffic, features
from womd_tools.behaviour.frenet import Lateral, Paths, ProposalConfig, _quartic, _quintic, generate

CFG = ProposalConfig()


@settings(max_examples=50, deadline=None)
@given(st.floats(0, 30), st.floats(-3, 3), st.floats(0, 30), st.floats(-4, 4), st.floats(-1, 1))
def test_polynomials_meet_their_boundary_conditions(v0, a0, v1, d0, d_rate0):
    t = np.linspace(0, 5.0, 5001)
    _s, v = _quartic(np.array(0.0), np.array(v0), np.array(a0), np.array(v1), t, 5.0)
    assert abs(v[0] - v0) < 1e-9
    assert abs(v[-1] - v1) < 1e-6
    assert abs(np.gradient(v, t)[-1]) < 1e-2  # zero terminal acceleration
    d, d_rate = _quintic(np.array(d0), np.array(d_rate0), np.array(0.0), np.array(3.5), t, 5.0)
    assert abs(d[0] - d0) < 1e-9
    assert abs(d[-1] - 3.5) < 1e-6
    assert abs(d_rate[-1]) < 1e-6
    assert abs(np.gradient(d_rate, t)[-1]) < 1e-2


def _curved_paths(radius: float = 60.0, points: int = 150) -> Paths:
    arc = np.arange(points) * 1.0
    theta = arc / radius
    xy = np.stack([radius * np.sin(theta), radius * (1 - np.cos(theta))], axis=-1)[None]
    return Paths.from_points(xy, np.ones((1, points), bool), spacing=1.0)


def _generate(paths: Paths, speed: float = 10.0) -> object:
    one = np.ones(1)
    return generate(
        paths,
        s0=0 * one,
        d0=0 * one,
        speed0=speed * one,
        accel0=0 * one,
        d_rate0=0 * one,
        speed_limit=15 * one,
        left_offset=3.5 * one,
        right_offset=np.full(1, np.nan),
        cfg=CFG,
    )


def test_a_lateral_target_reaches_the_neighbour_centreline_and_headings_follow_the_path():
    paths = _curved_paths()
    plans = _generate(paths)
    left = np.flatnonzero(plans.lateral == Lateral.LEFT)
    assert np.allclose(plans.d[0, left, -1], 3.5, atol=1e-6)
    assert not plans.valid[0, plans.lateral == Lateral.RIGHT].any()
    # The end point sits 3.5 m to the left of the path at the end's arc length.
    m = left[-1]
    x, y, h, _ = paths.at(plans.s[:, m, -1])
    expected = np.stack([x - 3.5 * np.sin(h), y + 3.5 * np.cos(h)], axis=-1)[0]
    assert np.linalg.norm(plans.xy[0, m, -1] - expected) < 1e-6
    keep = np.flatnonzero(plans.lateral == Lateral.KEEP)[-1]
    _, _, path_heading, _ = paths.at(plans.s[:, keep])
    assert np.abs(np.angle(np.exp(1j * (plans.heading[0, keep] - path_heading[0])))).max() < 1e-3
    assert plans.xy.shape == (1, CFG.num_proposals, CFG.num_steps, 2)


def _scene_inputs(
    others_xy: np.ndarray, width: float = 2.0, length: float = 4.0
) -> tuple[Plans, Traffic]:
    """A straight AV plan at 10 m/s along x; ``others_xy`` ``(N, T, 2)`` agents' positions."""
    t = np.arange(1, 51) * 0.1
    xy = np.stack([10 * t, np.zeros_like(t)], -1)[None, None]
    zeros = np.zeros((1, 1, 50))
    speed = np.full((1, 1, 50), 10.0)
    n = others_xy.shape[0]
    traffic = Traffic(
        xy=others_xy[None, None],
        heading=np.zeros((1, 1, n, 50)),
        valid=np.ones((1, 1, n, 50), bool),
        size=np.tile([[length, width]], (1, n, 1)),
        probability=np.ones((1, 1)),
    )
    plans = Plans(
        xy, zeros, speed, zeros, zeros, zeros, np.array([10.0]), np.array([[length, width]])
    )
    return plans, traffic


def _scene(others_xy: np.ndarray, width: float = 2.0, length: float = 4.0) -> np.ndarray:
    """The seven features of :func:`_scene_inputs`'s one plan."""
    return features(*_scene_inputs(others_xy, width, length))[0, 0]


def test_a_leader_at_a_known_gap_gives_the_known_headway():
    t = np.arange(1, 51) * 0.1
    gap = 10.0  # bumper to bumper: centres 14 m apart with 4 m long boxes
    leader = np.stack([10 * t + gap + 4.0, np.zeros_like(t)], -1)[None]
    f = _scene(leader)
    assert abs(f[4] - np.exp(-((gap / 10.0) ** 2))) < 1e-9  # HW = 10 m / 10 m/s = 1 s
    assert f[6] == 0  # no collision


def test_overlapping_boxes_collide_every_step():
    t = np.arange(1, 51) * 0.1
    overlapping = np.stack([10 * t + 1.0, np.zeros_like(t)], -1)[None]
    assert _scene(overlapping)[6] == 50


def test_an_agent_beside_gives_the_lateral_distance_value_and_nobody_beside_gives_zero():
    t = np.arange(1, 51) * 0.1
    beside = np.stack([10 * t, np.full_like(t, 3.0)], -1)[None]  # 1 m between the box sides
    assert abs(_scene(beside)[5] - np.exp(-1.0)) < 1e-9
    far = np.stack([10 * t + 200, np.full_like(t, 30.0)], -1)[None]
    assert _scene(far)[5] == 0
    assert _scene(far)[4] == 0


def test_every_agent_is_charged_and_followers_yield_exempts_only_the_avs_own_lane():
    """Both start 8 m behind, close at 14 m/s and run through the AV (a non-reactive
    prediction). By default both collisions cost, as the paper's features count every agent;
    with ``followers_yield`` the one in the AV's lane is its to avoid, while the one that
    starts in the lane beside and cuts across the AV is still charged."""
    t = np.arange(1, 51) * 0.1
    in_lane = np.stack([14 * t - 8.0, np.zeros_like(t)], -1)[None]
    from_beside = np.stack([14 * t - 8.0, np.maximum(3.5 - 2 * t, 0.0)], -1)[None]
    assert _scene(in_lane)[6] > 0
    assert _scene(from_beside)[6] > 0
    yielding = FeatureConfig(followers_yield=True)
    assert features(*_scene_inputs(in_lane), yielding)[0, 0, 6] == 0
    assert features(*_scene_inputs(from_beside), yielding)[0, 0, 6] == _scene(from_beside)[6]
