from __future__ import annotations

import numpy as np
import pytest

from womd_tools.errors import DecodeError, ValidationError
from womd_tools.scenario import Source, scenario_from_bytes, scenario_from_proto, wire
from womd_tools.scenario.decode import with_protobuf
from womd_tools.scenario.enums import MPH_TO_MPS, ObjectType, SignalState
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.scenario.validate import dangling_lane_links
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.world import WorldConfig, simulate


@pytest.fixture(scope="module")
def proto(scenario_bytes):
    return scenario_pb2().Scenario.FromString(scenario_bytes)


@pytest.fixture(scope="module")
def scenario(scenario_bytes):
    return scenario_from_bytes(scenario_bytes, Source("sample.tfrecord", 0, 0))


def naive_states(message) -> dict[str, np.ndarray]:
    """Per-element extraction through the protobuf API: the reference for the fast path."""
    names = (
        "center_x",
        "center_y",
        "center_z",
        "length",
        "width",
        "height",
        "heading",
        "velocity_x",
        "velocity_y",
        "valid",
    )
    table = np.array([[[getattr(s, n) for n in names] for s in t.states] for t in message.tracks])
    return dict(zip(names, np.moveaxis(table, -1, 0), strict=True))


def test_golden_counts_on_real_sample(scenario):
    assert scenario.scenario_id == "637f20cafde22ff8"
    assert scenario.num_steps == 91
    assert scenario.current_index == 10
    assert scenario.sdc_index == 82
    assert scenario.tracks.num_tracks == 83
    assert scenario.tracks.count_by_type() == {
        "unset": 0,
        "vehicle": 70,
        "pedestrian": 10,
        "cyclist": 3,
        "other": 0,
    }
    assert scenario.map.count_by_kind() == {
        "lane": 199,
        "road_line": 59,
        "road_edge": 28,
        "stop_sign": 8,
        "crosswalk": 4,
        "speed_bump": 3,
        "driveway": 0,
        "unknown": 0,
    }
    assert scenario.signals.num_frames == 91
    assert scenario.tracks_to_predict.tolist() == [72, 43, 42]
    assert scenario.tracks.types[scenario.sdc_index] == ObjectType.VEHICLE
    assert dangling_lane_links(scenario.map.lanes) == 0


def test_golden_values_on_real_sample(scenario):
    t = scenario.tracks
    assert (t.x[0, 0], t.y[0, 0]) == (-7792.00341796875, -6685.171875)
    assert t.heading[0, 0] == np.float32(-1.5452821)
    sdc = scenario.sdc_index
    assert t.ids[sdc] == 2406
    assert (t.x[sdc, 10], t.y[sdc, 10]) == (-7785.916487577568, -6683.40586769982)
    assert t.length[sdc, 10] == np.float32(5.286)
    assert t.valid[sdc].all()
    assert int(t.valid.sum()) == 4596
    np.testing.assert_allclose(np.diff(scenario.timestamps_s), 0.1, atol=1e-3)
    lanes = scenario.map.lanes
    k = int(np.flatnonzero(lanes.ids == 169)[0])
    assert lanes.speed_limit_mps[k] == pytest.approx(15.0 * MPH_TO_MPS)
    assert lanes.exit_lanes[k].tolist() == [158]
    assert lanes.left_neighbors[k].tolist() == [[154, 0, 5, 1, 5]]
    signals = scenario.signals
    assert signals.lane_ids.tolist()[:3] == [431, 432, 443]
    assert signals.states[0, 2] == SignalState.STOP
    np.testing.assert_allclose(
        signals.stop_points[0], [-7811.1817935320987, -6717.7573872755256, -185.15017390612329]
    )
    stop_sign = int(np.flatnonzero(scenario.map.stop_signs.ids == 594)[0])
    assert scenario.map.stop_signs.lanes[stop_sign].tolist() == [213, 212, 211, 210]


def api_points(messages, attribute: str) -> list[np.ndarray]:
    return [np.array([[p.x, p.y, p.z] for p in getattr(m, attribute)]) for m in messages]


def assert_decoded_as_the_api_reads(decoded, message) -> None:
    """Every state and map point decoded from wire bytes equals the protobuf API's value."""
    reference = naive_states(message)
    t = decoded.tracks
    ours = {
        "center_x": t.x,
        "center_y": t.y,
        "center_z": t.z,
        "length": t.length,
        "width": t.width,
        "height": t.height,
        "heading": t.heading,
        "velocity_x": t.vx,
        "velocity_y": t.vy,
        "valid": t.valid,
    }
    for name, values in ours.items():
        np.testing.assert_array_equal(values, reference[name].astype(values.dtype), err_msg=name)
    kinds = {
        "lane": (decoded.map.lanes.polylines, "polyline"),
        "road_line": (decoded.map.road_lines.points, "polyline"),
        "road_edge": (decoded.map.road_edges.points, "polyline"),
        "crosswalk": (decoded.map.crosswalks.points, "polygon"),
        "speed_bump": (decoded.map.speed_bumps.points, "polygon"),
        "driveway": (decoded.map.driveways.points, "polygon"),
    }
    for kind, (ragged, attribute) in kinds.items():
        messages = [getattr(f, kind) for f in message.map_features if f.HasField(kind)]
        expected = api_points(messages, attribute)
        assert len(ragged) == len(expected), kind
        for k, points in enumerate(expected):
            np.testing.assert_array_equal(ragged[k].reshape(-1, 3), points.reshape(-1, 3))


def test_fast_path_equals_protobuf_api(scenario, proto, scenario_bytes):
    assert_decoded_as_the_api_reads(scenario, proto)
    assert_decoded_as_the_api_reads(with_protobuf(scenario_bytes), proto)


def test_fast_path_equals_protobuf_api_on_a_synthetic_world():
    """A record of the synthetic world (its own byte layouts: states all valid, straight
    lanes) decodes from its bytes as the API reads it, through both entry points."""
    recording = simulate(0, "decode", "intersection", 5, WorldConfig(duration_s=9.1))
    message = scenario_message(recording, np.random.default_rng(0))
    data = message.SerializeToString()
    for decoded in (scenario_from_bytes(data), scenario_from_proto(message), with_protobuf(data)):
        assert_decoded_as_the_api_reads(decoded, message)
    assert scenario_from_bytes(data).map.lanes.polylines.values.shape[0] > 100
    # the fast path had every element's place: one span per track and per map feature
    spans = wire.value_spans(data, 2, 8)
    assert (len(spans[2]), len(spans[8])) == (len(message.tracks), len(message.map_features))


def test_unusual_layouts_fall_back_to_the_protobuf_api(proto):
    """States and points the numpy fast path of the protobuf reader does not recognise must
    still decode exactly (the compiled reader reads every layout: test_compiled_reader.py)."""
    message = scenario_pb2().Scenario()
    message.CopyFrom(proto)
    message.tracks[0].states[5].ClearField("velocity_y")  # a 54-byte state
    message.tracks[0].states[6].valid = True  # keeps the other fields
    message.tracks[1].states[0].heading = 0.0  # explicitly set default: still 59 bytes
    message.tracks[2].states[3].center_x = 1e300
    lane = next(f.lane for f in message.map_features if f.HasField("lane"))
    lane.polyline[1].ClearField("z")  # a 18-byte point in the middle of a polyline
    decoded = with_protobuf(message.SerializeToString())
    reference = naive_states(message)
    np.testing.assert_array_equal(decoded.tracks.vy, reference["velocity_y"].astype(np.float32))
    np.testing.assert_array_equal(decoded.tracks.valid, reference["valid"].astype(bool))
    assert decoded.tracks.x[2, 3] == 1e300
    expected = np.array([[p.x, p.y, p.z] for p in lane.polyline])
    np.testing.assert_array_equal(decoded.map.lanes.polylines[0], expected)


def test_unknown_map_feature_kind_is_counted_and_skipped(proto):
    message = scenario_pb2().Scenario()
    message.CopyFrom(proto)
    message.map_features.add(id=999_999)  # no feature_data set: a kind we do not know
    decoded = scenario_from_proto(message)
    assert decoded.map.num_unknown == 1
    assert decoded.map.count_by_kind()["lane"] == 199


def test_arrays_are_read_only(scenario):
    with pytest.raises(ValueError, match="read-only"):
        scenario.tracks.x[0, 0] = 1.0


def test_record_that_is_not_a_scenario():
    with pytest.raises(DecodeError, match=r"bad\.tfrecord: record 4 at byte 100: not a Scenario"):
        scenario_from_bytes(b"\xff\xff\xff\xff", Source("bad.tfrecord", 4, 100))
    with pytest.raises(ValidationError, match="not a Scenario: no scenario_id and no tracks"):
        scenario_from_bytes(b"", Source("bad.tfrecord", 0, 0))


@pytest.mark.parametrize(
    ("mutate", "problem"),
    [
        (lambda m: setattr(m, "sdc_track_index", 500), "sdc_track_index 500 outside"),
        (lambda m: setattr(m, "current_time_index", 91), "current_time_index 91 outside"),
        (lambda m: setattr(m.tracks[1], "id", m.tracks[0].id), "duplicate track id"),
        (lambda m: setattr(m.tracks[0].states[0], "center_x", float("nan")), "non-finite x"),
        (lambda m: m.tracks[3].states.pop(), "has 90 states but the scenario has 91"),
        (lambda m: m.tracks_to_predict.add(track_index=83), "tracks_to_predict index 83"),
        (lambda m: m.dynamic_map_states.add(), "92 dynamic map states for 91 timestamps"),
    ],
)
def test_broken_invariants_are_validation_errors(proto, mutate, problem):
    message = scenario_pb2().Scenario()
    message.CopyFrom(proto)
    if problem == "non-finite x":
        message.tracks[0].states[0].valid = True
    mutate(message)
    with pytest.raises(ValidationError, match=problem) as info:
        scenario_from_proto(message, Source("s.tfrecord", 7, 123))
    assert "s.tfrecord: record 7 at byte 123: scenario '637f20cafde22ff8'" in str(info.value)
