from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from womd_tools.errors import ConfigError
from womd_tools.scenario import scenario_from_bytes
from womd_tools.scenario.enums import ObjectType
from womd_tools.windows import WindowConfig, windows_from_scenario


@pytest.fixture(scope="module")
def scenario(scenario_bytes):
    return scenario_from_bytes(scenario_bytes)


def test_sample_gives_three_windows_with_nearest_agents(scenario):
    cfg = WindowConfig()
    w = windows_from_scenario(scenario, cfg)
    assert w.current_step.tolist() == [19, 29, 39]
    assert w.window_index.tolist() == [0, 1, 2]
    t = scenario.tracks
    sdc = scenario.sdc_index
    for k, step in enumerate(w.current_step.tolist()):
        # Brute force: every kept agent valid at t, by distance to the AV, nearest 10.
        d = np.hypot(t.x[:, step] - t.x[sdc, step], t.y[:, step] - t.y[sdc, step])
        ok = t.valid[:, step] & np.isin(t.types, [1, 2, 3]) & (d <= 100.0)
        ok[sdc] = False
        expected = [i for i in np.argsort(d, kind="stable") if ok[i]][:10]
        assert w.track_index[k, 0] == sdc
        assert w.track_index[k, 1:].tolist() == expected
        assert w.ids[k].tolist() == t.ids[[sdc, *expected]].tolist()
        # States are copied exactly from the decoded scenario.
        np.testing.assert_array_equal(w.history["x"][k, 0], t.x[sdc, step - 19 : step + 1])
        np.testing.assert_array_equal(w.future["vy"][k, 3], t.vy[expected[2], step + 1 : step + 51])
        np.testing.assert_array_equal(
            w.future_valid[k, 5], t.valid[expected[4], step + 1 : step + 51]
        )
        assert tuple(w.av_pose[k]) == (
            t.x[sdc, step],
            t.y[sdc, step],
            np.float64(t.heading[sdc, step]),
        )
    assert w.ids[0, :4].tolist() == [2406, 1584, 1580, 1588]


def test_settings_shape_the_windows(scenario):
    cfg = WindowConfig(num_agents=3, agent_types=(ObjectType.PEDESTRIAN,), stride=5)
    w = windows_from_scenario(scenario, cfg)
    assert w.current_step.tolist() == [19, 24, 29, 34, 39]
    assert w.ids.shape == (5, 4)
    assert set(w.types[:, 1:][w.slot_valid[:, 1:]].tolist()) == {int(ObjectType.PEDESTRIAN)}


def test_padding_when_few_agents_are_near(scenario):
    w = windows_from_scenario(scenario, WindowConfig(max_distance_m=0.1))
    assert (w.ids[:, 1:] == -1).all()
    assert not w.slot_valid[:, 1:].any()
    assert not w.history_valid[:, 1:].any()
    assert (w.history["x"][:, 1:] == 0).all()


@given(
    num_steps=st.integers(1, 400),
    th=st.integers(1, 30),
    tf=st.integers(1, 80),
    stride=st.integers(1, 20),
)
def test_current_steps_keep_history_and_future_inside(num_steps, th, tf, stride):
    steps = WindowConfig(history_steps=th, future_steps=tf, stride=stride).current_steps(num_steps)
    assert all(t - th + 1 >= 0 and t + tf <= num_steps - 1 for t in steps.tolist())
    if num_steps >= th + tf:
        assert steps[0] == th - 1
        assert steps[-1] + stride + tf > num_steps - 1  # no further window fits
    assert np.all(np.diff(steps) == stride)


def test_window_counts_for_91_and_199_steps():
    cfg = WindowConfig()
    assert len(cfg.current_steps(91)) == 3
    assert len(cfg.current_steps(199)) == 13


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match=r"^stride must be in \[1, 199\], got 0$"):
        WindowConfig(stride=0)
    with pytest.raises(ConfigError, match=r"windows\.stride must be in \[1, 199\]"):
        WindowConfig.of({"stride": 0})
