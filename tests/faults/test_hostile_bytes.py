"""Hostile bytes: mutated real records and hand-made bad scenarios. Every input either
decodes or raises one of our typed errors naming the file, the record and the problem; the
job around it quarantines the record and processes the rest. Test names state the outcome."""

from __future__ import annotations

import struct

import numpy as np
import polars as pl
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from womd_tools.cli.main import main
from womd_tools.errors import RecordError, RecordTooLargeError, WomdError
from womd_tools.io import TFRecordReader, TFRecordWriter
from womd_tools.io.tfrecord import masked_crc32c
from womd_tools.scenario import scenario_from_bytes
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.tables.content import read_table

FUZZ = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@pytest.fixture(scope="module")
def framed(scenario_bytes, tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("framed") / "one.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(scenario_bytes)
    return path.read_bytes()


def _frame(payload: bytes, length: int | None = None) -> bytes:
    header = struct.pack("<Q", len(payload) if length is None else length)
    return (
        header
        + struct.pack("<I", masked_crc32c(header))
        + payload
        + struct.pack("<I", masked_crc32c(payload))
    )


def _attempt(fn):
    """(result, None) or (None, the typed error); any other exception escapes the test."""
    try:
        return fn(), None
    except WomdError as err:
        return None, err


def _read_all(path) -> list[bytes]:
    return [record.data for record in TFRecordReader(path)]


@FUZZ
@given(data=st.data())
def test_mutated_tfrecords_decode_or_raise_a_typed_error(framed, tmp_path, data):
    blob = bytearray(framed)
    for _ in range(data.draw(st.integers(1, 8))):
        at = data.draw(st.integers(0, len(blob) - 1))
        blob[at] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(blob)))
    if data.draw(st.booleans()):
        blob = blob[:cut]
    path = tmp_path / "fuzzed.tfrecord"
    path.write_bytes(bytes(blob))
    records, err = _attempt(lambda: _read_all(path))
    if err is not None:
        assert isinstance(err, RecordError), repr(err)
        assert all((err.path, err.record_index >= 0, err.offset >= 0, err.problem)), err
    else:
        assert all(isinstance(r, bytes) for r in records)


@FUZZ
@given(data=st.data())
def test_mutated_scenarios_decode_or_raise_a_typed_error(scenario_bytes, data):
    blob = bytearray(scenario_bytes)
    for _ in range(data.draw(st.integers(1, 6))):
        at = data.draw(st.integers(0, len(blob) - 1))
        blob[at] = data.draw(st.integers(0, 255))
    scenario, err = _attempt(lambda: scenario_from_bytes(bytes(blob)))
    if err is not None:
        assert str(err)
    else:
        assert scenario.tracks.num_tracks > 0


@pytest.mark.parametrize(
    ("length", "name"),
    [(2**62, "huge"), (2**64 - 1, "negative_looking")],
)
def test_length_fields_beyond_the_bound_are_refused_before_allocation(tmp_path, length, name):
    path = tmp_path / f"{name}.tfrecord"
    path.write_bytes(_frame(b"x" * 16, length=length))
    with pytest.raises(RecordTooLargeError, match="record 0 at byte 0"):
        _read_all(path)


def test_a_zero_length_record_reads_as_empty_and_is_quarantined_as_no_scenario(tmp_path):
    path = tmp_path / "zero.tfrecord"
    path.write_bytes(_frame(b""))
    assert _read_all(path) == [b""]
    outcome = _job_on(tmp_path, [b""])
    assert outcome["quarantined"] == 1


def _scenario(scenario_bytes):
    return scenario_pb2().Scenario.FromString(scenario_bytes)


def _job_on(tmp_path, payloads: list[bytes]) -> dict[str, object]:
    """A shard of a good scenario followed by ``payloads``, through windows + maps."""
    shard = tmp_path / "in" / "hostile.tfrecord"
    shard.parent.mkdir(parents=True, exist_ok=True)
    with TFRecordWriter(shard) as writer:
        for payload in payloads:
            writer.write(payload)
    out = tmp_path / "out"
    rc = main(
        [
            "stage=windows",
            "+stages=[windows,maps]",
            f"input={shard}",
            f"out={out}",
            "progress=false",
            "max_error_share=1.0",
        ]
    )
    assert rc == 0
    quarantine = out / "quarantine"
    rows = pl.read_parquet(quarantine / "*.parquet") if list(quarantine.glob("*.parquet")) else None
    windows = read_table(out, "windows") if (out / "windows").exists() else None
    return {
        "quarantined": 0 if rows is None else rows.height,
        "problems": [] if rows is None else rows.get_column("problem").to_list(),
        "records": [] if rows is None else rows.get_column("source_record").to_list(),
        "windows": 0 if windows is None else windows.num_rows,
        "out": out,
    }


def _bad(scenario_bytes, edit) -> bytes:
    message = _scenario(scenario_bytes)
    message.scenario_id = "hostile"
    edit(message)
    return message.SerializeToString()


def _assert_quarantined(outcome, phrase):
    assert outcome["quarantined"] == 1
    assert outcome["records"] == [1]
    assert phrase in outcome["problems"][0], outcome["problems"]
    assert outcome["windows"] == 3  # the good scenario is still processed


def test_nan_coordinates_are_quarantined(scenario_bytes, tmp_path):
    def edit(m):
        m.tracks[m.sdc_track_index].states[15].center_x = float("nan")

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "non-finite x")


def test_infinite_map_coordinates_are_quarantined(scenario_bytes, tmp_path):
    def edit(m):
        lane = next(f for f in m.map_features if f.HasField("lane")).lane
        lane.polyline[0].x = float("inf")

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "non-finite coordinates")


def test_sdc_index_out_of_range_is_quarantined(scenario_bytes, tmp_path):
    def edit(m):
        m.sdc_track_index = 10_000

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "sdc_track_index 10000 outside")


def test_no_tracks_is_quarantined(scenario_bytes, tmp_path):
    def edit(m):
        del m.tracks[:]
        del m.tracks_to_predict[:]
        m.sdc_track_index = 0

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "no tracks")


def test_duplicate_track_ids_are_quarantined(scenario_bytes, tmp_path):
    def edit(m):
        m.tracks[1].id = m.tracks[0].id

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "duplicate track id")


def _windows_of(outcome, scenario_id="hostile"):
    table = pl.from_arrow(read_table(outcome["out"], "maps"))
    return table.filter(pl.col("scenario_id") == scenario_id)


def test_no_lanes_is_processed_with_no_routes(scenario_bytes, tmp_path):
    def edit(m):
        keep = [f for f in m.map_features if not f.HasField("lane")]
        del m.map_features[:]
        m.map_features.extend(keep)

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    assert outcome["quarantined"] == 0
    maps = _windows_of(outcome)
    assert maps.height == 3
    assert (maps.get_column("av_reference_route") == -1).all()
    assert maps.get_column("route_count").arr.max().max() == 0


def test_lanes_cut_to_one_point_with_stale_neighbour_ranges_are_quarantined(
    scenario_bytes, tmp_path
):
    def edit(m):
        for feature in m.map_features:
            if feature.HasField("lane"):
                del feature.lane.polyline[1:]

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    _assert_quarantined(outcome, "index range out of its polyline")


def test_lanes_with_one_point_and_no_neighbours_are_processed(scenario_bytes, tmp_path):
    def edit(m):
        for feature in m.map_features:
            if feature.HasField("lane"):
                lane = feature.lane
                del lane.polyline[1:]
                for field in (
                    "left_neighbors",
                    "right_neighbors",
                    "left_boundaries",
                    "right_boundaries",
                ):
                    del getattr(lane, field)[:]

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    assert outcome["quarantined"] == 0
    assert _windows_of(outcome).height == 3


def test_lane_links_that_point_nowhere_are_processed(scenario_bytes, tmp_path):
    def edit(m):
        for feature in m.map_features:
            if feature.HasField("lane"):
                feature.lane.exit_lanes.append(987_654_321)
                feature.lane.entry_lanes.append(987_654_322)

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    assert outcome["quarantined"] == 0
    maps = _windows_of(outcome)
    assert (maps.get_column("av_reference_route") >= 0).all()


def test_200000_map_points_are_processed(scenario_bytes, tmp_path):
    def edit(m):
        lane = next(f for f in m.map_features if f.HasField("lane")).lane
        start = lane.polyline[0]
        xs = start.x + np.arange(200_000) * 0.01
        for x in xs.tolist():
            lane.polyline.add(x=x, y=start.y, z=start.z)

    outcome = _job_on(tmp_path, [scenario_bytes, _bad(scenario_bytes, edit)])
    assert outcome["quarantined"] == 0
    assert _windows_of(outcome).height == 3


def test_a_record_that_is_not_a_scenario_is_quarantined(scenario_bytes, tmp_path):
    outcome = _job_on(tmp_path, [scenario_bytes, b"\x08\x01not a scenario at all"])
    assert outcome["quarantined"] == 1
    assert outcome["records"] == [1]
