"""The compiled Scenario reader (``_scenario_wire.c``) against the protobuf reader: the same
arrays wherever it accepts a record, and a decline (so the protobuf reader's result) for
every encoding it does not read itself. Test names state the outcome."""

from __future__ import annotations

from dataclasses import fields, is_dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from womd_tools.errors import WomdError
from womd_tools.scenario import decode, scenario_from_bytes
from womd_tools.scenario.decode import with_protobuf
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.world import WorldConfig, simulate


def differences(a: object, b: object, path: str = "scenario") -> list[str]:
    """Where two decoded scenarios differ: every array's dtype, shape and bytes, every
    scalar."""
    if is_dataclass(a):
        return [
            d
            for f in fields(a)
            for d in differences(getattr(a, f.name), getattr(b, f.name), f"{path}.{f.name}")
        ]
    if isinstance(a, np.ndarray):
        same = a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        return [] if same else [f"{path}: {a.dtype}{a.shape} vs {b.dtype}{b.shape}"]
    return [] if a == b else [f"{path}: {a!r} vs {b!r}"]


def outcome(read, data: bytes) -> tuple[str, object]:
    try:
        return "decoded", read(data)
    except WomdError as err:
        return type(err).__name__, str(err)


def assert_same_outcome(data: bytes) -> None:
    ours, reference = outcome(scenario_from_bytes, data), outcome(with_protobuf, data)
    assert ours[0] == reference[0], (ours, reference)
    if ours[0] == "decoded":
        assert differences(ours[1], reference[1]) == []
    else:
        assert ours[1] == reference[1]


def test_the_compiled_reader_is_built():
    assert decode._scenario_wire is not None, (
        "womd_tools/scenario/_scenario_wire.c is not built: pip install -e . builds it"
    )


def test_it_reads_the_real_sample_as_protobuf_does(scenario_bytes):
    assert decode._scenario_wire.decode(scenario_bytes) is not None  # accepted, not declined
    assert differences(scenario_from_bytes(scenario_bytes), with_protobuf(scenario_bytes)) == []


def test_it_reads_a_synthetic_world_as_protobuf_does():
    recording = simulate(3, "compiled", "intersection", 6, WorldConfig(duration_s=9.1))
    data = scenario_message(recording, np.random.default_rng(1)).SerializeToString()
    assert decode._scenario_wire.decode(data) is not None
    assert differences(scenario_from_bytes(data), with_protobuf(data)) == []


def _key(number: int, wire: int) -> bytes:
    return _varint(number << 3 | wire)


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        out.append(value & 0x7F | (0x80 if value > 0x7F else 0))
        value >>= 7
        if not value:
            return bytes(out)


def _len(number: int, payload: bytes) -> bytes:
    return _key(number, 2) + _varint(len(payload)) + payload


def _feature(proto, kind: str):
    return next(f for f in proto.map_features if f.HasField(kind))


@pytest.fixture(scope="module")
def proto(scenario_bytes):
    return scenario_pb2().Scenario.FromString(scenario_bytes)


def _lane_with(proto, extra: bytes) -> bytes:
    """A map feature: a lane of the sample with ``extra`` bytes inside its LaneCenter."""
    feature = _feature(proto, "lane")
    return _key(1, 0) + _varint(77_777) + _len(3, feature.lane.SerializeToString() + extra)


# Appended to the sample record: (what, bytes, whether the compiled reader reads them itself)
EDITS = [
    # protobuf writes entry_lanes packed; an unpacked list is the same list
    ("unpacked entry lanes", lambda p: _len(8, _lane_with(p, _key(9, 0) + _varint(5))), True),
    ("a field this schema does not have", lambda p: _len(99, b"\x08\x01"), True),
    ("a negative int32 (ten-byte varint)", lambda p: _key(10, 0) + _varint(2**64 - 3), True),
    ("the timestamps again, unpacked", lambda p: _key(1, 1) + b"\0" * 8, True),
    (
        "a map feature with two kinds (oneof)",
        lambda p: _len(8, _lane_with(p, b"") + _len(4, b"")),
        False,
    ),
    (
        "a signal stop point given twice (merged)",
        lambda p: _len(7, _len(1, _len(3, b"") * 2)),
        False,
    ),
    (
        "an undeclared object type",
        lambda p: _len(2, _key(1, 0) + b"\x01" + _key(2, 0) + b"\x09"),
        False,
    ),
    ("a group", lambda p: _key(15, 3) + _key(15, 4), False),
    ("the lidar field", lambda p: _len(12, b""), False),
    ("a known field with another wire type", lambda p: _key(6, 1) + b"\0" * 8, False),
]


@pytest.mark.parametrize(("what", "edit", "compiled"), EDITS, ids=[e[0] for e in EDITS])
def test_unusual_encodings_decode_as_protobuf_reads_them(
    scenario_bytes, proto, what, edit, compiled
):
    data = scenario_bytes + edit(proto)
    assert (decode._scenario_wire.decode(data) is not None) == compiled, what
    assert_same_outcome(data)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_mutated_records_have_the_same_outcome_through_both_readers(scenario_bytes, data):
    """Random byte edits: the decoded arrays, or the typed error and its message, are the
    protobuf reader's, whichever reader the record went to."""
    blob = bytearray(scenario_bytes)
    for _ in range(data.draw(st.integers(1, 6))):
        blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
    if data.draw(st.booleans()):
        blob = blob[: data.draw(st.integers(0, len(blob)))]
    assert_same_outcome(bytes(blob))


def test_a_group_inside_a_track_decodes_as_protobuf_reads_it(scenario_bytes, proto):
    """Groups are unknown fields to protobuf; neither reader's walk follows them."""
    track = type(proto.tracks[0])()
    track.CopyFrom(proto.tracks[0])
    track.id = 10**6  # a new track, not a duplicate
    data = scenario_bytes + _len(2, track.SerializeToString() + _key(15, 3) + _key(15, 4))
    assert decode._scenario_wire.decode(data) is None
    assert_same_outcome(data)
    assert scenario_from_bytes(data).tracks.num_tracks == len(proto.tracks) + 1


def test_map_features_of_mixed_kinds_in_any_order_decode_as_protobuf_reads_them(proto):
    """Each kind's points are cut from one flat list: a slice where the kind's features are
    consecutive (as in WOMD), a gather where kinds interleave."""
    message = type(proto)()
    message.CopyFrom(proto)
    features = list(message.map_features)
    order = np.random.default_rng(0).permutation(len(features))
    del message.map_features[:]
    message.map_features.extend(features[i] for i in order)
    assert [f.id for f in message.map_features] == [proto.map_features[i].id for i in order]
    data = message.SerializeToString()
    assert decode._scenario_wire.decode(data) is not None
    assert differences(scenario_from_bytes(data), with_protobuf(data)) == []


def test_a_job_without_the_compiled_reader_says_so_and_writes_the_same_tables(
    scenario_path, tmp_path, monkeypatch, capsys
):
    from womd_tools.cli.main import main
    from womd_tools.tables.content import read_table

    def job(out):
        assert main([f"input={scenario_path}", f"out={out}", "progress=false"]) == 0
        return read_table(out, "windows")

    compiled = job(tmp_path / "compiled")
    assert "not built" not in capsys.readouterr().err
    monkeypatch.setattr(decode, "_scenario_wire", None)
    fallback = job(tmp_path / "protobuf")
    assert "the compiled Scenario reader" in capsys.readouterr().err
    assert fallback.equals(compiled)
