"""Factories: Scenario protos (bytes or messages) to the typed :class:`Scenario`.

Nothing downstream of these factories touches a raw proto. The scalar fields and the small
repeated ones go through the upb protobuf API; the big repeated sub-messages (track states,
polyline points) are read by :mod:`womd_tools.scenario.wire` from the record's own bytes
(one walk finds where each track and map feature lies; nothing is re-serialised), with numpy,
falling back to the API for any element whose layout it does not recognise.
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
)
from womd_tools.scenario.validate import validate_scenario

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


def scenario_from_bytes(data: bytes, source: Source | None = None) -> Scenario:
    """Parses and decodes one serialized ``waymo.open_dataset.Scenario``.

    Raises:
        DecodeError: the bytes are not a parseable Scenario.
        ValidationError: they parse, but the content breaks an invariant.
    """
    source = source or Source()
    message_type = scenario_pb2().Scenario
    try:
        message = message_type.FromString(data)
    except Exception as err:  # protobuf raises its own DecodeError type
        raise source.error(DecodeError, f"not a Scenario proto: {err}") from err
    return _scenario(message, data, source)


def scenario_from_proto(message: Any, source: Source | None = None) -> Scenario:
    """Decodes a parsed Scenario message and validates the result.

    The message is serialised once, so that its big repeated parts are read from wire bytes
    as a record's are.
    """
    return _scenario(message, message.SerializeToString(), source or Source())


def _scenario(message: Any, data: bytes, source: Source) -> Scenario:
    """``message`` parsed from ``data``: scalars through the API, states and points from
    the bytes."""
    if not message.scenario_id and not message.tracks:
        raise source.error(ValidationError, "not a Scenario: no scenario_id and no tracks")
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
    scenario = Scenario(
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
        extras={"layout": "scenario", "source": source.path, "record": str(source.record_index)},
    )
    validate_scenario(scenario, source)
    return scenario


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
    firsts = np.full(num_tracks, -1, dtype=np.int64)
    for i, (track, (start, end)) in enumerate(
        zip(tracks, _element_spans(spans, num_tracks), strict=True)
    ):
        if len(track.states) != num_steps:
            raise source.error(
                ValidationError,
                f"scenario {scenario_id!r}: track {i} (id {track.id}) has "
                f"{len(track.states)} states "
                f"but the scenario has {num_steps} timestamps",
            )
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
    offsets = np.zeros(len(messages) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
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
    offsets = np.zeros(len(containers) + 1, dtype=np.int64)
    np.cumsum(counts, out=offsets[1:])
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
    steps: list[int] = []
    lanes: list[int] = []
    states: list[int] = []
    first_report: dict[int, Any] = {}
    for t, frame in enumerate(dynamic_map_states):
        for lane_state in frame.lane_states:
            lane = lane_state.lane
            steps.append(t)
            lanes.append(lane)
            states.append(lane_state.state)
            if lane not in first_report:
                first_report[lane] = lane_state
    num_frames = max(num_steps, len(dynamic_map_states))
    lane_ids, column = np.unique(np.asarray(lanes, dtype=np.int64), return_inverse=True)
    state_grid = np.zeros((num_frames, lane_ids.shape[0]), dtype=np.int8)
    observed = np.zeros((num_frames, lane_ids.shape[0]), dtype=bool)
    state_grid[steps, column] = states
    observed[steps, column] = True
    stop_points = np.asarray(
        [(p.x, p.y, p.z) for p in (first_report[lane].stop_point for lane in lane_ids.tolist())],
        dtype=np.float64,
    ).reshape(-1, 3)
    return SignalStates(
        lane_ids=lane_ids, states=state_grid, stop_points=stop_points, observed=observed
    )
