"""The synthetic scenario built in memory (what the closed loop decides from) is the one its
proto decodes to (what ``womd-prep synth`` writes): every array of every field equal."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from womd_tools.scenario.decode import scenario_from_proto
from womd_tools.synth.proto import GlobalFrame, road_features, scenario_message, scenario_of
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate


def _equal(a: object, b: object, where: str) -> None:
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if f.name != "extras":  # the decoder's provenance: the record it came from
                _equal(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert a.dtype == b.dtype, (where, a.dtype, b.dtype)
        assert a.shape == b.shape, (where, a.shape, b.shape)
        np.testing.assert_array_equal(a, b, err_msg=where)
    else:
        assert a == b, (where, a, b)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_the_scenario_built_in_memory_is_the_one_its_proto_decodes_to(layout):
    cfg = WorldConfig(duration_s=3.0)
    recording = simulate(LAYOUTS.index(layout), f"s-{layout}", layout, 5, cfg)
    decoded = scenario_from_proto(scenario_message(recording, np.random.default_rng(3)))
    frame = GlobalFrame.draw(np.random.default_rng(3), len(recording.x))
    built = scenario_of(recording, frame, road_features(recording.road, frame))
    assert (~recording.valid).any()  # invalid states too
    assert recording.signal_lanes.size or layout != "intersection"  # and signals
    _equal(built, decoded, "scenario")
