"""Factories: Scenario protos (bytes or messages) to the typed :class:`Scenario`.

Nothing downstream of these factories touches a raw proto. Two readers give the same
arrays:

- **compiled** (``_scenario_wire.c``, built by the install): one pass over the record's
  bytes in C, for the plain encoding protobuf writes, which is every WOMD record. It
  declines anything else (malformed bytes, groups, merged sub-messages, undeclared enum
  values, the lidar fields) and the record goes to the second reader.
- **protobuf** (the reference): the upb API parses the record; the scalar fields and the
  small repeated ones are read through it, the big repeated sub-messages (track states,
  polyline points) by :mod:`womd_tools.scenario.wire` from the record's own bytes with
  numpy, falling back to the API for any element whose layout it does not recognise. Parse
  errors are raised from here.

``tests/unit/scenario/test_decode.py`` holds both to the protobuf API's own reading, and
``test_compiled_reader.py`` holds them to each other, on mutated records too.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from operator import attrgetter
from typing import Any

import numpy as np

from womd_tools.errors import DecodeError, ValidationError
from womd_tools.scenario import wire
from womd_tools.scenario.enums import MPH_TO_MPS
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.scenario.source import Source
from womd_tools.scenario.types import (
    Lanes,
    MapFeatures,
    Polylines,
    Ragged,
    Scenario,
    SignalStates,
    StopSigns,
    Tracks,
    offsets_of,
    range_indices,
)
from womd_tools.scenario.validate import validate_scenario

try:  # built by the install (setup.py); without a C compiler, every record takes protobuf's path
    from womd_tools.scenario import _scenario_wire
except ImportError:  # pragma: no cover - the suite requires it (test_compiled_reader.py)
    _scenario_wire = None  # type: ignore[assignment]

_STATE_CHANNELS = (
    ("center_x", 2, "<f8"),
    ("center_y", 3, "<f8"),
    ("center_z", 4, "<f8"),
    ("length", 5, "<f4"),
    ("width", 6, "<f4"),
    ("height", 7, "<f4"),
    ("heading", 8, "<f4"),
    ("velocity_x", 9, "<f4"),
    ("velocity_y", 10, "<f4"),
    ("valid", 11, "u1"),
)
_SCENARIO_TRACKS, _SCENARIO_MAP_FEATURES = 2, 8  # field numbers in Scenario
_TRACK_STATES_FIELD = 3
_STATE_LAYOUTS = (
    wire.Layout(_TRACK_STATES_FIELD, _STATE_CHANNELS),
    # Invalid steps in real WOMD carry only center_z and valid=false.
    wire.Layout(_TRACK_STATES_FIELD, (_STATE_CHANNELS[2], _STATE_CHANNELS[9])),
)
# Our Tracks field names, in _STATE_CHANNELS order.
_TRACK_FIELDS = ("x", "y", "z", "length", "width", "height", "heading", "vx", "vy", "valid")
_POINT_MEMBERS = (("x", 1, "<f8"), ("y", 2, "<f8"), ("z", 3, "<f8"))


COMPILED_READER_MISSING = (
    "the compiled Scenario reader (womd_tools/scenario/_scenario_wire.c) is not built: "
    "records are decoded through protobuf, about 3x slower, with the same results; "
    "`pip install -e .` builds it (it needs a C compiler)"
)


def compiled_reader_built() -> bool:
    """Whether records are read by the compiled reader (else all go through protobuf)."""
    return _scenario_wire is not None


def scenario_from_bytes(data: bytes, source: Source | None = None) -> Scenario:
    """Parses and decodes one serialized ``waymo.open_dataset.Scenario``.

    Raises:
        DecodeError: the bytes are not a parseable Scenario.
        ValidationError: they parse, but the content breaks an invariant.
    """
    source = source or Source()
    scenario = _compiled_scenario(data, source)
    return _validated(scenario, source) if scenario is not None else with_protobuf(data, source)


def scenario_from_proto(message: Any, source: Source | None = None) -> Scenario:
    """Decodes a parsed Scenario message and validates the result.

    The message is serialised once, so that its big repeated parts are read from wire bytes
    as a record's are.
    """
    source = source or Source()
    data = message.SerializeToString()
    scenario = _compiled_scenario(data, source)
    return _validated(
        scenario if scenario is not None else _scenario(message, data, source), source
    )


def with_protobuf(data: bytes, source: Source | None = None) -> Scenario:
    """:func:`scenario_from_bytes` through the protobuf reader alone: the reference, and the
    reader of every record the compiled one declines."""
    source = source or Source()
    try:
        message = scenario_pb2().Scenario.FromString(data)
    except Exception as err:  # protobuf raises its own DecodeError type
        raise source.error(DecodeError, f"not a Scenario proto: {err}") from err
    return _validated(_scenario(message, data, source), source)


def _validated(scenario: Scenario, source: Source) -> Scenario:
    validate_scenario(scenario, source)
    return scenario


def _scenario(message: Any, data: bytes, source: Source) -> Scenario:
    """``message`` parsed from ``data``: scalars through the API, states and points from
    the bytes."""
    _check_not_empty(message.scenario_id, len(message.tracks), source)
    timestamps = np.asarray(message.timestamps_seconds, dtype=np.float64)
    spans = wire.value_spans(data, _SCENARIO_TRACKS, _SCENARIO_MAP_FEATURES)
    tracks = tracks_from_wire(
        message.tracks,
        data,
        spans[_SCENARIO_TRACKS],
        timestamps.shape[0],
        source,
        message.scenario_id,
    )
    return Scenario(
        scenario_id=message.scenario_id,
        timestamps_s=timestamps,
        current_index=int(message.current_time_index),
        sdc_index=int(message.sdc_track_index),
        tracks=tracks,
        map=map_from_wire(message.map_features, data, spans[_SCENARIO_MAP_FEATURES]),
        signals=signals_from_proto(message.dynamic_map_states, timestamps.shape[0]),
        tracks_to_predict=np.asarray(
            [p.track_index for p in message.tracks_to_predict], dtype=np.int64
        ),
        prediction_difficulty=np.asarray(
            [p.difficulty for p in message.tracks_to_predict], dtype=np.int8
        ),
        objects_of_interest=np.asarray(message.objects_of_interest, dtype=np.int64),
        extras=_provenance(source),
    )


def _provenance(source: Source) -> dict[str, str]:
    return {"layout": "scenario", "source": source.path, "record": str(source.record_index)}


def _check_not_empty(scenario_id: str, num_tracks: int, source: Source) -> None:
    if not scenario_id and not num_tracks:
        raise source.error(ValidationError, "not a Scenario: no scenario_id and no tracks")


def _check_state_counts(
    counts: list[int], ids: list[int], num_steps: int, source: Source, scenario_id: str
) -> None:
    """Every track has one state per timestamp, or the first that has not is named."""
    for i, (count, track_id) in enumerate(zip(counts, ids, strict=True)):
        if count != num_steps:
            raise source.error(
                ValidationError,
                f"scenario {scenario_id!r}: track {i} (id {track_id}) has {count} states "
                f"but the scenario has {num_steps} timestamps",
            )


def _element_spans(spans: list[tuple[int, int]], count: int) -> list[tuple[int, int]]:
    """Spans of a repeated field's elements; none (all read through the API) if they do not
    pair one to one with the parsed elements, which bytes the message was parsed from
    always do."""
    return spans if len(spans) == count else [(-1, -1)] * count


def tracks_from_wire(
    tracks: Any,
    buf: bytes,
    spans: list[tuple[int, int]],
    num_steps: int,
    source: Source,
    scenario_id: str = "",
) -> Tracks:
    """All tracks' states as ``(A, T)`` arrays, read from ``buf`` where the layout allows.

    ``spans[i]`` is where track ``i``'s own bytes lie in ``buf``.
    """
    num_tracks = len(tracks)
    _check_state_counts(
        [len(t.states) for t in tracks], [t.id for t in tracks], num_steps, source, scenario_id
    )
    firsts = np.full(num_tracks, -1, dtype=np.int64)
    for i, (start, end) in enumerate(_element_spans(spans, num_tracks)):
        if start >= 0:
            firsts[i] = wire.find_field(buf, _TRACK_STATES_FIELD, start, end)

    columns = {
        name: np.zeros(num_tracks * num_steps, dtype=np.float64 if fmt == "<f8" else np.float32)
        for name, _, fmt in _STATE_CHANNELS
    }
    starts = wire.chain_starts(buf, firsts, num_steps).reshape(-1)
    which = wire.gather(buf, starts, _STATE_LAYOUTS, columns)
    exact = wire.exact_prefix(which, np.arange(0, num_tracks * num_steps + 1, max(num_steps, 1)))
    # Whatever the fast path did not decode exactly is read through the protobuf API.
    for flat in np.flatnonzero(~exact).tolist():
        state = tracks[flat // num_steps].states[flat % num_steps]
        for name, _, _ in _STATE_CHANNELS:
            columns[name][flat] = getattr(state, name)

    arrays = {
        ours: columns[theirs].reshape(num_tracks, num_steps)
        for ours, (theirs, _, _) in zip(_TRACK_FIELDS, _STATE_CHANNELS, strict=True)
    }
    arrays["valid"] = arrays["valid"] != 0
    return Tracks(
        ids=np.asarray([t.id for t in tracks], dtype=np.int64),
        types=np.asarray([t.object_type for t in tracks], dtype=np.int8),
        **arrays,
    )


def points_from_wire(
    buf: bytes, firsts: np.ndarray, messages: list[Any], field_number: int, attribute: str
) -> Ragged:
    """The ``MapPoint`` lists ``attribute`` (field ``field_number``) of each message, as
    ``(P, 3)``; ``firsts[i]`` is where message ``i``'s first point lies in ``buf`` (-1: read
    its points through the API)."""
    layout = wire.Layout(field_number, _POINT_MEMBERS)
    counts = np.asarray([len(getattr(m, attribute)) for m in messages], dtype=np.int64)
    offsets = offsets_of(counts)
    # Points are consecutive; while each is exactly the 29-byte layout, point j of a list
    # starts at first + 29 j. exact_prefix() accepts a point only if all before it matched.
    owner = np.repeat(np.arange(len(messages)), counts)
    within = np.arange(offsets[-1]) - offsets[owner]
    starts = np.where(firsts[owner] >= 0, firsts[owner] + layout.element_size * within, -1)
    columns = {name: np.zeros(int(offsets[-1]), dtype=np.float64) for name in ("x", "y", "z")}
    which = wire.gather(buf, starts, (layout,), columns)
    values = np.stack([columns["x"], columns["y"], columns["z"]], axis=1)
    for flat in np.flatnonzero(~wire.exact_prefix(which, offsets)).tolist():
        point = getattr(messages[owner[flat]], attribute)[int(within[flat])]
        values[flat] = (point.x, point.y, point.z)
    return Ragged(values=values, offsets=offsets)


def _flat(containers: list[Any], fields: tuple[str, ...] = ()) -> Ragged:
    """Ragged int64 lists from repeated fields: of integers (no ``fields``), or of
    sub-messages, one row of their integer ``fields`` each."""
    counts = np.fromiter(map(len, containers), dtype=np.int64, count=len(containers))
    offsets = offsets_of(counts)
    items = itertools.chain.from_iterable(containers)
    if not fields:
        values = np.fromiter(items, dtype=np.int64, count=int(offsets[-1]))
        return Ragged(values=values, offsets=offsets)
    row = attrgetter(*fields)
    rows = np.asarray([row(item) for item in items], dtype=np.int64)
    return Ragged(values=rows.reshape(-1, len(fields)), offsets=offsets)


_NEIGHBOR_FIELDS = (  # in NeighborField order
    "feature_id",
    "self_start_index",
    "self_end_index",
    "neighbor_start_index",
    "neighbor_end_index",
)
_BOUNDARY_FIELDS = (  # in BoundaryField order
    "lane_start_index",
    "lane_end_index",
    "boundary_feature_id",
    "boundary_type",
)


# Where each map feature kind's message lies inside ``MapFeature``, and its point list inside
# that message (map.proto); stop signs have a single position instead.
_KIND_FIELDS = {
    "lane": (3, 8),
    "road_line": (4, 2),
    "road_edge": (5, 2),
    "stop_sign": (7, 0),
    "crosswalk": (8, 1),
    "speed_bump": (9, 1),
    "driveway": (10, 1),
}
_POLYGON_KINDS = ("crosswalk", "speed_bump", "driveway")


@dataclass
class _Kind:
    """The features of one kind: their ids, messages and first points' places in the bytes."""

    ids: list[int] = field(default_factory=list)
    messages: list[Any] = field(default_factory=list)
    spans: list[tuple[int, int]] = field(default_factory=list)  # each feature's own bytes

    def points(self, buf: bytes, kind: str, attribute: str) -> Ragged:
        kind_field, points_field = _KIND_FIELDS[kind]
        firsts = np.full(len(self.messages), -1, dtype=np.int64)
        for i, (start, end) in enumerate(self.spans):
            if start >= 0:
                inner_start, inner_end = wire.find_value(buf, kind_field, start, end)
                if inner_start >= 0:
                    firsts[i] = wire.find_field(buf, points_field, inner_start, inner_end)
        return points_from_wire(buf, firsts, self.messages, points_field, attribute)

    def polylines(self, buf: bytes, kind: str, attribute: str) -> Polylines:
        return Polylines(
            ids=np.asarray(self.ids, dtype=np.int64),
            types=np.asarray([getattr(m, "type", 0) for m in self.messages], dtype=np.int8),
            points=self.points(buf, kind, attribute),
        )


def map_from_wire(features: Any, buf: bytes, spans: list[tuple[int, int]]) -> MapFeatures:
    """Groups map features by kind; a kind this code does not know is counted and skipped.

    ``spans[i]`` is where feature ``i``'s own bytes lie in ``buf``.
    """
    by_kind = {kind: _Kind() for kind in _KIND_FIELDS}
    num_unknown = 0
    for feature, span in zip(features, _element_spans(spans, len(features)), strict=True):
        kind = feature.WhichOneof("feature_data")
        if kind not in by_kind:
            num_unknown += 1
            continue
        group = by_kind[kind]
        group.ids.append(feature.id)
        group.messages.append(getattr(feature, kind))
        group.spans.append(span)

    lane_group, sign_group = by_kind["lane"], by_kind["stop_sign"]
    lanes, signs = lane_group.messages, sign_group.messages
    polygons = {kind: by_kind[kind].polylines(buf, kind, "polygon") for kind in _POLYGON_KINDS}
    return MapFeatures(
        lanes=Lanes(
            ids=np.asarray(lane_group.ids, dtype=np.int64),
            types=np.asarray([m.type for m in lanes], dtype=np.int8),
            speed_limit_mps=np.asarray(
                [m.speed_limit_mph * MPH_TO_MPS for m in lanes], dtype=np.float32
            ),
            interpolating=np.asarray([m.interpolating for m in lanes], dtype=bool),
            polylines=lane_group.points(buf, "lane", "polyline"),
            entry_lanes=_flat([m.entry_lanes for m in lanes]),
            exit_lanes=_flat([m.exit_lanes for m in lanes]),
            left_neighbors=_flat([m.left_neighbors for m in lanes], _NEIGHBOR_FIELDS),
            right_neighbors=_flat([m.right_neighbors for m in lanes], _NEIGHBOR_FIELDS),
            left_boundaries=_flat([m.left_boundaries for m in lanes], _BOUNDARY_FIELDS),
            right_boundaries=_flat([m.right_boundaries for m in lanes], _BOUNDARY_FIELDS),
        ),
        road_lines=by_kind["road_line"].polylines(buf, "road_line", "polyline"),
        road_edges=by_kind["road_edge"].polylines(buf, "road_edge", "polyline"),
        stop_signs=StopSigns(
            ids=np.asarray(sign_group.ids, dtype=np.int64),
            positions=np.asarray(
                [(m.position.x, m.position.y, m.position.z) for m in signs], dtype=np.float64
            ).reshape(-1, 3),
            lanes=_flat([m.lane for m in signs]),
        ),
        crosswalks=polygons["crosswalk"],
        speed_bumps=polygons["speed_bump"],
        driveways=polygons["driveway"],
        num_unknown=num_unknown,
    )


def signals_from_proto(dynamic_map_states: Any, num_steps: int) -> SignalStates:
    """Signal states on the union of lanes seen at any step, ``(T, L)``.

    A lane's stop point is taken from its first report (it does not move between steps).
    """
    reports = [
        (t, lane_state.lane, lane_state.state, lane_state.stop_point)
        for t, frame in enumerate(dynamic_map_states)
        for lane_state in frame.lane_states
    ]
    return _signal_grid(
        np.asarray([r[0] for r in reports], dtype=np.int64),
        np.asarray([r[1] for r in reports], dtype=np.int64),
        np.asarray([r[2] for r in reports], dtype=np.int64),
        np.asarray([(p.x, p.y, p.z) for *_, p in reports], dtype=np.float64).reshape(-1, 3),
        max(num_steps, len(dynamic_map_states)),
    )


def _signal_grid(
    steps: np.ndarray,
    lanes: np.ndarray,
    states: np.ndarray,
    stop_points: np.ndarray,
    num_frames: int,
) -> SignalStates:
    """The ``(T, L)`` grid from every lane report, in wire order: ``steps``, ``lanes`` and
    ``states`` ``(n,)``, each report's stop point ``(n, 3)``. A lane's stop point is taken
    from its first report (it does not move between steps); a lane reported twice in one
    step keeps the later state."""
    lane_ids, first, column = np.unique(lanes, return_index=True, return_inverse=True)
    state_grid = np.zeros((num_frames, lane_ids.shape[0]), dtype=np.int8)
    observed = np.zeros((num_frames, lane_ids.shape[0]), dtype=bool)
    state_grid[steps, column] = states
    observed[steps, column] = True
    return SignalStates(
        lane_ids=lane_ids, states=state_grid, stop_points=stop_points[first], observed=observed
    )


# The compiled reader's outputs, in _scenario_wire.c's order: name, dtype, values per row.
_COMPILED_OUTPUTS = (
    ("timestamps", "<f8", 1),
    ("track_ids", "<i8", 1),
    ("track_types", "<i8", 1),
    ("track_states", "<i8", 1),
    ("state_xyz", "<f8", 3),
    ("state_box", "<f4", 6),
    ("state_valid", "u1", 1),
    ("signal_rows", "<i8", 3),
    ("signal_stops", "<f8", 3),
    ("predict_rows", "<i8", 2),
    ("interest", "<i8", 1),
    ("feature_ids", "<i8", 1),
    ("feature_kinds", "<i8", 1),
    ("feature_types", "<i8", 1),
    ("feature_points", "<i8", 1),
    ("points", "<f8", 3),
    ("lane_speed", "<f8", 1),
    ("lane_interpolating", "u1", 1),
    ("entry_count", "<i8", 1),
    ("entry", "<i8", 1),
    ("exit_count", "<i8", 1),
    ("exit", "<i8", 1),
    ("left_neighbor_count", "<i8", 1),
    ("left_neighbors", "<i8", 5),
    ("right_neighbor_count", "<i8", 1),
    ("right_neighbors", "<i8", 5),
    ("left_boundary_count", "<i8", 1),
    ("left_boundaries", "<i8", 4),
    ("right_boundary_count", "<i8", 1),
    ("right_boundaries", "<i8", 4),
    ("sign_lane_count", "<i8", 1),
    ("sign_lanes", "<i8", 1),
)
_BOX_FIELDS = ("length", "width", "height", "heading", "vx", "vy")  # state_box's columns


def _compiled_scenario(data: bytes, source: Source) -> Scenario | None:
    """The scenario from the compiled reader, unvalidated; None where it is not built or
    declines the bytes (they are then read with protobuf)."""
    if _scenario_wire is None:
        return None
    decoded = _scenario_wire.decode(data)
    if decoded is None:
        return None
    raw_id, current_index, sdc_index, num_frames, *buffers = decoded
    try:
        scenario_id = raw_id.decode("utf-8")
    except UnicodeDecodeError:
        return None  # whatever protobuf makes of it
    out = {}
    for (name, dtype, width), buffer in zip(_COMPILED_OUTPUTS, buffers, strict=True):
        values = np.frombuffer(buffer, dtype=dtype)
        out[name] = values.reshape(-1, width) if width > 1 else values
    _check_not_empty(scenario_id, out["track_ids"].shape[0], source)
    timestamps = out["timestamps"]
    num_tracks, num_steps = out["track_ids"].shape[0], timestamps.shape[0]
    _check_state_counts(
        out["track_states"].tolist(), out["track_ids"].tolist(), num_steps, source, scenario_id
    )
    xyz = out["state_xyz"].reshape(num_tracks, num_steps, 3)
    box = out["state_box"].reshape(num_tracks, num_steps, 6)
    tracks = Tracks(
        ids=out["track_ids"],
        types=out["track_types"].astype(np.int8),
        **{axis: np.ascontiguousarray(xyz[..., k]) for k, axis in enumerate("xyz")},
        **{name: np.ascontiguousarray(box[..., k]) for k, name in enumerate(_BOX_FIELDS)},
        valid=out["state_valid"].reshape(num_tracks, num_steps) != 0,
    )
    rows, stops = out["signal_rows"], out["signal_stops"]
    predict = out["predict_rows"]
    return Scenario(
        scenario_id=scenario_id,
        timestamps_s=timestamps,
        current_index=current_index,
        sdc_index=sdc_index,
        tracks=tracks,
        map=_compiled_map(out),
        signals=_signal_grid(rows[:, 0], rows[:, 1], rows[:, 2], stops, max(num_steps, num_frames)),
        tracks_to_predict=predict[:, 0].copy(),
        prediction_difficulty=predict[:, 1].astype(np.int8),
        objects_of_interest=out["interest"],
        extras=_provenance(source),
    )


def _compiled_map(out: dict[str, np.ndarray]) -> MapFeatures:
    """The map from the compiled reader's per-feature outputs: each kind's features in file
    order, their points cut from the one flat point list."""
    kinds, counts = out["feature_kinds"], out["feature_points"]
    ends = np.cumsum(counts)
    starts = ends - counts

    def points_of(mask: np.ndarray) -> Ragged:
        chosen, which = counts[mask], np.flatnonzero(mask)
        if which.size == 0 or which[-1] - which[0] + 1 == which.size:  # one run: a slice
            span = slice(starts[which[0]], ends[which[-1]]) if which.size else slice(0, 0)
            return Ragged.from_counts(out["points"][span], chosen)
        return Ragged.from_counts(out["points"][range_indices(starts[mask], chosen)], chosen)

    def polylines(kind: str) -> Polylines:
        mask = kinds == _KIND_FIELDS[kind][0]
        return Polylines(
            ids=out["feature_ids"][mask],
            types=out["feature_types"][mask].astype(np.int8),
            points=points_of(mask),
        )

    lane = kinds == _KIND_FIELDS["lane"][0]
    sign = kinds == _KIND_FIELDS["stop_sign"][0]
    return MapFeatures(
        lanes=Lanes(
            ids=out["feature_ids"][lane],
            types=out["feature_types"][lane].astype(np.int8),
            speed_limit_mps=(out["lane_speed"] * MPH_TO_MPS).astype(np.float32),
            interpolating=out["lane_interpolating"] != 0,
            polylines=points_of(lane),
            entry_lanes=Ragged.from_counts(out["entry"], out["entry_count"]),
            exit_lanes=Ragged.from_counts(out["exit"], out["exit_count"]),
            left_neighbors=Ragged.from_counts(out["left_neighbors"], out["left_neighbor_count"]),
            right_neighbors=Ragged.from_counts(out["right_neighbors"], out["right_neighbor_count"]),
            left_boundaries=Ragged.from_counts(out["left_boundaries"], out["left_boundary_count"]),
            right_boundaries=Ragged.from_counts(
                out["right_boundaries"], out["right_boundary_count"]
            ),
        ),
        road_lines=polylines("road_line"),
        road_edges=polylines("road_edge"),
        stop_signs=StopSigns(
            ids=out["feature_ids"][sign],
            positions=points_of(sign).values,
            lanes=Ragged.from_counts(out["sign_lanes"], out["sign_lane_count"]),
        ),
        crosswalks=polylines("crosswalk"),
        speed_bumps=polylines("speed_bump"),
        driveways=polylines("driveway"),
        num_unknown=int((kinds == 0).sum()),
    )
