"""The WOMD ``tf.Example`` layout, decoded into the same typed :class:`Scenario`.

That layout is a flattened, fixed-size rendering of a scenario and holds less:

- tracks: a fixed number of agent slots (128) x (10 past + 1 current + 80 future); unused
  slots (id -1) are dropped; ``z`` comes from ``state/*/z``, heading from ``bbox_yaw``;
- map: roadgraph *samples* (points with a type and a feature id), regrouped here into
  polylines per id. It has **no lane graph** (entry/exit lanes, neighbours and boundaries
  are empty), **no speed limits** (``speed_limit_mps`` is NaN), no stop-sign-to-lane links
  and no ``interpolating`` flag;
- signals: up to 16 lanes per step with state and stop point (as in the Scenario layout);
- timestamps: per step, from ``traffic_light_state/*/timestamp_micros``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from womd_tools.errors import DecodeError, ValidationError
from womd_tools.scenario.example_proto import example_class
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

_PHASES = ("past", "current", "future")
# Roadgraph sample types of the tf.Example layout.
_LANE_TYPES = {1: 1, 2: 2, 3: 3}  # -> LaneType
_ROAD_LINE_TYPES = {t: t - 5 for t in range(6, 14)}  # 6..13 -> RoadLineType 1..8
_ROAD_EDGE_TYPES = {15: 1, 16: 2}  # -> RoadEdgeType
_STOP_SIGN, _CROSSWALK, _SPEED_BUMP, _DRIVEWAY = 17, 18, 19, 20


class _Features:
    """Typed access to the feature map of one Example, naming the key in errors."""

    def __init__(self, example: Any, source: Source) -> None:
        self._map = example.features.feature
        self._source = source

    def __contains__(self, key: str) -> bool:
        return key in self._map

    def get(self, key: str, dtype: type) -> np.ndarray:
        if key not in self._map:
            raise self._source.error(ValidationError, f"tf.Example lacks feature {key!r}")
        feature = self._map[key]
        kind = feature.WhichOneof("kind")
        if kind is None:
            return np.zeros(0, dtype=dtype)
        return np.asarray(getattr(feature, kind).value, dtype=dtype)

    def steps(self, prefix: str, name: str, dtype: type, num_slots: int) -> np.ndarray:
        """``(num_slots, T)``: past, current and future of one per-slot feature."""
        parts = [self.get(f"{prefix}/{phase}/{name}", dtype) for phase in _PHASES]
        try:
            return np.concatenate([p.reshape(num_slots, -1) for p in parts], axis=1)
        except ValueError as err:
            raise self._source.error(
                ValidationError, f"{prefix}/*/{name} does not reshape to {num_slots} slots"
            ) from err


def scenario_from_example_bytes(data: bytes, source: Source | None = None) -> Scenario:
    """Parses one serialized WOMD ``tf.Example`` and decodes it."""
    source = source or Source()
    try:
        example = example_class().FromString(data)
    except Exception as err:  # protobuf raises its own DecodeError type
        raise source.error(DecodeError, f"not a tf.Example proto: {err}") from err
    features = _Features(example, source)
    if "scenario/id" not in features:
        raise source.error(ValidationError, "not a WOMD tf.Example: no scenario/id")
    ids = features.get("state/id", np.float64).astype(np.int64)
    num_slots = ids.shape[0]
    keep = np.flatnonzero(ids >= 0)
    tracks = _tracks(features, num_slots, keep)
    timestamps = (
        np.concatenate(
            [features.get(f"traffic_light_state/{p}/timestamp_micros", np.int64) for p in _PHASES]
        ).astype(np.float64)
        / 1e6
    )
    is_sdc = features.get("state/is_sdc", np.int64)[keep]
    predict = features.get("state/tracks_to_predict", np.int64)[keep]
    interest = features.get("state/objects_of_interest", np.int64)[keep]
    sdc = np.flatnonzero(is_sdc > 0)
    scenario = Scenario(
        scenario_id=bytes(features.get("scenario/id", object)[0]).decode(),
        timestamps_s=timestamps,
        current_index=int(features.get("state/past/x", np.float32).size // num_slots),
        sdc_index=int(sdc[0]) if sdc.size else -1,
        tracks=tracks,
        map=_map(features),
        signals=_signals(features),
        tracks_to_predict=np.flatnonzero(predict > 0).astype(np.int64),
        prediction_difficulty=features.get("state/difficulty_level", np.int8)[keep][predict > 0],
        objects_of_interest=tracks.ids[interest > 0],
        extras={"layout": "tf_example", "source": source.path, "record": str(source.record_index)},
    )
    validate_scenario(scenario, source)
    return scenario


def _tracks(features: _Features, num_slots: int, keep: np.ndarray) -> Tracks:
    def steps(name: str, dtype: type = np.float32) -> np.ndarray:
        rows: np.ndarray = features.steps("state", name, dtype, num_slots)[keep]
        return rows

    return Tracks(
        ids=features.get("state/id", np.float64).astype(np.int64)[keep],
        types=features.get("state/type", np.float32).astype(np.int8)[keep],
        x=steps("x", np.float64),
        y=steps("y", np.float64),
        z=steps("z", np.float64),
        length=steps("length"),
        width=steps("width"),
        height=steps("height"),
        heading=steps("bbox_yaw"),
        vx=steps("velocity_x"),
        vy=steps("velocity_y"),
        valid=steps("valid", np.int64) > 0,
    )


def _group(ids: np.ndarray, points: np.ndarray, mask: np.ndarray) -> tuple[np.ndarray, Ragged]:
    """Samples of the selected feature ids, regrouped into one polyline per id."""
    order = np.flatnonzero(mask)
    order = order[np.argsort(ids[order], kind="stable")]  # samples keep their order per id
    unique, starts = np.unique(ids[order], return_index=True)
    offsets = np.append(starts, order.shape[0]).astype(np.int64)
    return unique.astype(np.int64), Ragged(values=points[order], offsets=offsets)


def _polylines(
    ids: np.ndarray, types: np.ndarray, xyz: np.ndarray, table: dict[int, int], valid: np.ndarray
) -> Polylines:
    """The features whose sample type is in ``table``, typed by ``table[sample type]``."""
    mask = valid & np.isin(types, list(table))
    feature_ids, points = _group(ids, xyz, mask)
    first_type = types[mask][np.unique(ids[mask], return_index=True)[1]]
    mapped = np.asarray([table[int(t)] for t in first_type], dtype=np.int8)
    return Polylines(ids=feature_ids, types=mapped, points=points)


def _map(features: _Features) -> MapFeatures:
    ids = features.get("roadgraph_samples/id", np.int64)
    types = features.get("roadgraph_samples/type", np.int64)
    valid = features.get("roadgraph_samples/valid", np.int64) > 0
    xyz = features.get("roadgraph_samples/xyz", np.float64).reshape(-1, 3)
    lanes = _polylines(ids, types, xyz, _LANE_TYPES, valid)
    num_lanes = lanes.ids.shape[0]
    empty_ints = Ragged(values=np.zeros(0, np.int64), offsets=np.zeros(num_lanes + 1, np.int64))

    def empty_rows(width: int) -> Ragged:
        return Ragged(
            values=np.zeros((0, width), np.int64), offsets=np.zeros(num_lanes + 1, np.int64)
        )

    signs = _polylines(ids, types, xyz, {_STOP_SIGN: 0}, valid)
    return MapFeatures(
        lanes=Lanes(
            ids=lanes.ids,
            types=lanes.types,
            speed_limit_mps=np.full(num_lanes, np.nan, dtype=np.float32),
            interpolating=np.zeros(num_lanes, dtype=bool),
            polylines=lanes.points,
            entry_lanes=empty_ints,
            exit_lanes=empty_ints,
            left_neighbors=empty_rows(5),
            right_neighbors=empty_rows(5),
            left_boundaries=empty_rows(4),
            right_boundaries=empty_rows(4),
        ),
        road_lines=_polylines(ids, types, xyz, _ROAD_LINE_TYPES, valid),
        road_edges=_polylines(ids, types, xyz, _ROAD_EDGE_TYPES, valid),
        stop_signs=StopSigns(
            ids=signs.ids,
            positions=signs.points.values[signs.points.offsets[:-1]],
            lanes=Ragged(
                values=np.zeros(0, np.int64), offsets=np.zeros(len(signs.ids) + 1, np.int64)
            ),
        ),
        crosswalks=_polylines(ids, types, xyz, {_CROSSWALK: 0}, valid),
        speed_bumps=_polylines(ids, types, xyz, {_SPEED_BUMP: 0}, valid),
        driveways=_polylines(ids, types, xyz, {_DRIVEWAY: 0}, valid),
    )


def _signals(features: _Features) -> SignalStates:
    def steps(name: str, dtype: type) -> np.ndarray:
        parts = [features.get(f"traffic_light_state/{p}/{name}", dtype) for p in _PHASES]
        width = parts[1].shape[0]  # the current step has one row of all signal slots
        return np.concatenate([p.reshape(-1, width) for p in parts], axis=0)  # (T, slots)

    lane = steps("id", np.int64)
    valid = steps("valid", np.int64) > 0
    state = steps("state", np.int64)
    xyz = np.stack([steps(c, np.float64) for c in ("x", "y", "z")], axis=-1)
    lane_ids = np.unique(lane[valid])
    step, slot = np.nonzero(valid)
    column = np.searchsorted(lane_ids, lane[step, slot])
    states = np.zeros((lane.shape[0], lane_ids.shape[0]), dtype=np.int8)
    observed = np.zeros_like(states, dtype=bool)
    states[step, column] = state[step, slot]
    observed[step, column] = True
    stop_points = np.zeros((lane_ids.shape[0], 3), dtype=np.float64)
    stop_points[column[::-1]] = xyz[step[::-1], slot[::-1]]  # first report wins
    return SignalStates(
        lane_ids=lane_ids.astype(np.int64),
        states=states,
        stop_points=stop_points,
        observed=observed,
    )
