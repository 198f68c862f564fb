from __future__ import annotations

import numpy as np
import pytest

from womd_tools.errors import ValidationError
from womd_tools.io import TFRecordReader
from womd_tools.scenario.example_proto import example_class
from womd_tools.scenario.reader import detect_layout, read_scenarios
from womd_tools.scenario.source import Source
from womd_tools.scenario.tf_example import scenario_from_example_bytes


@pytest.fixture(scope="module")
def example_bytes(example_path) -> bytes:
    (record,) = TFRecordReader(example_path)
    return record.data


def test_golden_counts_on_real_example(example_bytes):
    s = scenario_from_example_bytes(example_bytes)
    assert s.scenario_id == "a3bb37c25ce56418"
    assert (s.num_steps, s.current_index, s.sdc_index) == (91, 10, 8)
    assert s.tracks.num_tracks == 128
    assert s.tracks.count_by_type()["vehicle"] == 119
    # All 20,000 valid samples of this record are lanes (2, 3), lines (6, 7, 11, 12) or
    # edges (15, 16), regrouped by id without losing one.
    num_points = (
        s.map.lanes.polylines.values.shape[0]
        + s.map.road_lines.points.values.shape[0]
        + s.map.road_edges.points.values.shape[0]
    )
    assert num_points == 20000
    assert np.isnan(s.map.lanes.speed_limit_mps).all()  # the layout has no speed limits
    assert len(s.map.lanes.exit_lanes.values) == 0  # nor a lane graph
    assert s.signals.lane_ids.shape[0] == 21
    np.testing.assert_allclose(s.timestamps_s[:3], [0.0, 0.099979, 0.19997])
    assert s.tracks.x[0, 10] == np.float32(-348.28179931640625)


def test_layout_is_detected_per_file(example_bytes, scenario_bytes, example_path):
    assert detect_layout(example_bytes) == "tf_example"
    assert detect_layout(scenario_bytes) == "scenario"
    (record,) = read_scenarios(example_path)
    assert record.scenario is not None
    assert record.scenario.extras["layout"] == "tf_example"


def test_example_without_scenario_id_is_refused():
    data = example_class()().SerializeToString()
    with pytest.raises(ValidationError, match=r"x\.tfrecord: record 2 .* no scenario/id"):
        scenario_from_example_bytes(data, Source("x.tfrecord", 2, 40))


def test_example_missing_a_feature_names_it(example_bytes):
    example = example_class().FromString(example_bytes)
    del example.features.feature["state/past/velocity_x"]
    with pytest.raises(ValidationError, match="lacks feature 'state/past/velocity_x'"):
        scenario_from_example_bytes(example.SerializeToString())
