"""A synthetic :class:`Recording` as a genuine WOMD ``Scenario`` proto
(:func:`scenario_message`, what ``womd-prep synth`` writes), or as the decoded
:class:`~womd_tools.scenario.types.Scenario` that proto reads back as, built in memory
(:func:`scenario_of`, what the closed loop builds its windows from at every decision:
``tests/unit/synth/test_proto.py`` holds the two equal array for array).

Each scenario is placed in its own global frame (a random rotation and an offset of a few
kilometres, as WOMD's coordinates are), so that nothing downstream can lean on the road's
construction frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from womd_tools.geometry import wrap_angle
from womd_tools.scenario.enums import MPH_TO_MPS
from womd_tools.scenario.protos import scenario_pb2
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
from womd_tools.synth.roads import Road
from womd_tools.synth.world import Recording
from womd_tools.timing import STEP_S


def _frame(rng: np.random.Generator) -> tuple[float, np.ndarray]:
    return float(rng.uniform(-np.pi, np.pi)), rng.uniform(-5000.0, 5000.0, 2)


@dataclass(frozen=True)
class GlobalFrame:
    """Where a recording's road frame lies in its scenario's global one, and its tracks'
    ids: the random draws of one scenario, in the order :func:`scenario_message` makes
    them."""

    theta: float
    shift: np.ndarray  # (2,)
    track_ids: np.ndarray  # (A,) int64

    @classmethod
    def draw(cls, rng: np.random.Generator, tracks: int) -> GlobalFrame:
        theta, shift = _frame(rng)
        ids = rng.choice(np.arange(100, 100 + 20 * tracks), size=tracks, replace=False)
        return cls(theta, shift, ids.astype(np.int64))

    def points(self, points: np.ndarray) -> np.ndarray:
        return _to_global(points, self.theta, self.shift)

    def states(self, recording: Recording) -> tuple[np.ndarray, ...]:
        """The tracks' ``x, y, heading, vx, vy`` ``(A, T)`` in the global frame."""
        xy = self.points(np.stack([recording.x, recording.y], axis=-1).reshape(-1, 2))
        x, y = xy.reshape((*recording.x.shape, 2)).transpose(2, 0, 1)
        c, s = np.cos(self.theta), np.sin(self.theta)
        vx = c * recording.vx - s * recording.vy
        vy = s * recording.vx + c * recording.vy
        return x, y, wrap_angle(recording.heading + self.theta), vx, vy


def _to_global(points: np.ndarray, theta: float, shift: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    rotated = points @ np.array([[c, s], [-s, c]])
    out: np.ndarray = rotated + shift
    return out


def _polyline(target: Any, points: np.ndarray, z: float = 0.0) -> None:
    for x, y in points.tolist():
        target.add(x=x, y=y, z=z)


def _map_features(message: Any, road: Road, theta: float, shift: np.ndarray) -> None:
    def g(points: np.ndarray) -> np.ndarray:
        return _to_global(points, theta, shift)

    for lane in sorted(road.lanes.values(), key=lambda lane: lane.id):
        feature = message.map_features.add(id=lane.id)
        centre = feature.lane
        centre.speed_limit_mph = lane.speed_limit_mph
        centre.type = int(lane.type)
        centre.interpolating = lane.interpolating
        _polyline(centre.polyline, g(lane.points))
        centre.entry_lanes.extend(lane.entries)
        centre.exit_lanes.extend(lane.exits)
        last = len(lane.points) - 1
        for boundary, field in (
            (lane.left_boundary, centre.left_boundaries),
            (lane.right_boundary, centre.right_boundaries),
        ):
            if boundary is not None:
                field.add(
                    lane_start_index=0,
                    lane_end_index=last,
                    boundary_feature_id=boundary[0],
                    boundary_type=boundary[1],
                )
        for neighbour, field in (
            (lane.left, centre.left_neighbors),
            (lane.right, centre.right_neighbors),
        ):
            if neighbour is not None:
                other = len(road.lanes[neighbour].points) - 1
                field.add(
                    feature_id=neighbour,
                    self_start_index=0,
                    self_end_index=last,
                    neighbor_start_index=0,
                    neighbor_end_index=other,
                )
    for line_id, kind, points in road.lines:
        feature = message.map_features.add(id=line_id)
        feature.road_line.type = kind
        _polyline(feature.road_line.polyline, g(points))
    for edge_id, kind, points in road.edges:
        feature = message.map_features.add(id=edge_id)
        feature.road_edge.type = kind
        _polyline(feature.road_edge.polyline, g(points))
    for sign_id, lanes, position in road.stop_signs:
        feature = message.map_features.add(id=sign_id)
        feature.stop_sign.lane.extend(lanes)
        x, y = g(position[None])[0].tolist()
        feature.stop_sign.position.x, feature.stop_sign.position.y = x, y
    for crosswalk_id, polygon in road.crosswalks:
        feature = message.map_features.add(id=crosswalk_id)
        _polyline(feature.crosswalk.polygon, g(polygon))


def scenario_message(recording: Recording, rng: np.random.Generator) -> Any:
    """The ``Scenario`` proto of ``recording`` in a random global frame."""
    pb = scenario_pb2()
    frame = GlobalFrame.draw(rng, len(recording.x))
    theta, shift, ids = frame.theta, frame.shift, frame.track_ids
    message = pb.Scenario(scenario_id=recording.scenario_id)
    steps = recording.x.shape[1]
    message.timestamps_seconds.extend(_timestamps(steps).tolist())
    message.current_time_index = recording.current_index
    x, y, heading, vx, vy = frame.states(recording)
    for i in range(len(x)):
        track = message.tracks.add(id=int(ids[i]), object_type=int(recording.types[i]))
        length, width, height = recording.size[i].tolist()
        for t in range(steps):
            if recording.valid[i, t]:
                track.states.add(
                    center_x=float(x[i, t]),
                    center_y=float(y[i, t]),
                    center_z=0.8,
                    length=length,
                    width=width,
                    height=height,
                    heading=float(heading[i, t]),
                    velocity_x=float(vx[i, t]),
                    velocity_y=float(vy[i, t]),
                    valid=True,
                )
            else:
                track.states.add(
                    center_x=-1.0,
                    center_y=-1.0,
                    center_z=-1.0,
                    length=-1.0,
                    width=-1.0,
                    height=-1.0,
                    heading=-1.0,
                    velocity_x=-1.0,
                    velocity_y=-1.0,
                    valid=False,
                )
    message.sdc_track_index = 0
    for i in recording.tracks_to_predict:
        message.tracks_to_predict.add(track_index=i, difficulty=0)
    stop_points = _stop_points(recording, frame)
    for t in range(steps):
        frame = message.dynamic_map_states.add()
        for k, lane_id in enumerate(recording.signal_lanes.tolist()):
            state = frame.lane_states.add(
                lane=int(lane_id), state=int(recording.signal_states[t, k])
            )
            state.stop_point.x, state.stop_point.y = stop_points[lane_id].tolist()
    _map_features(message, recording.road, theta, shift)
    return message


def _timestamps(steps: int) -> np.ndarray:
    out: np.ndarray = (np.arange(steps) * STEP_S).round(6)
    return out


def _stop_points(recording: Recording, frame: GlobalFrame) -> dict[int, np.ndarray]:
    """Each signal-controlled lane's stop point, global: its centre line's end."""
    lanes = recording.road.lanes
    return {
        lane_id: frame.points(lanes[int(lane_id)].points[-1][None])[0]
        for lane_id in recording.signal_lanes.tolist()
    }


# --- the same scenario, in memory -------------------------------------------------------

INVALID_STATE = -1.0  # what an invalid track state holds in the proto's every field


def scenario_of(recording: Recording, frame: GlobalFrame, road: MapFeatures) -> Scenario:
    """The :class:`Scenario` that ``scenario_from_proto(scenario_message(recording, rng))``
    decodes, with ``frame`` the draws of that ``rng`` (:meth:`GlobalFrame.draw`) and
    ``road`` the recording's road in it (:func:`road_features`, the same for every
    recording of one road: built once)."""
    x, y, heading, vx, vy = frame.states(recording)
    valid = np.asarray(recording.valid, bool)
    size = np.broadcast_to(recording.size[:, None, :], (*valid.shape, 3))

    def state(values: np.ndarray, invalid: float, dtype: type) -> np.ndarray:
        out: np.ndarray = np.where(valid, values, invalid).astype(dtype)
        return out

    tracks = Tracks(
        ids=frame.track_ids,
        types=np.asarray(recording.types, np.int8),
        x=state(x, INVALID_STATE, np.float64),
        y=state(y, INVALID_STATE, np.float64),
        z=state(np.full(valid.shape, 0.8), INVALID_STATE, np.float64),
        length=state(size[..., 0], INVALID_STATE, np.float32),
        width=state(size[..., 1], INVALID_STATE, np.float32),
        height=state(size[..., 2], INVALID_STATE, np.float32),
        heading=state(heading, INVALID_STATE, np.float32),
        vx=state(vx, INVALID_STATE, np.float32),
        vy=state(vy, INVALID_STATE, np.float32),
        valid=valid.copy(),
    )
    steps = valid.shape[1]
    lanes = np.asarray(recording.signal_lanes, np.int64)
    order = np.argsort(lanes, kind="stable")  # the decoder's lanes are sorted by id
    stops = _stop_points(recording, frame)
    signals = SignalStates(
        lane_ids=lanes[order],
        states=np.asarray(recording.signal_states, np.int8)[:, order].copy(),
        stop_points=np.array(
            [[*stops[int(lane)], 0.0] for lane in lanes[order]], np.float64
        ).reshape(-1, 3),
        observed=np.ones((steps, len(lanes)), bool),
    )
    empty = np.zeros(0, np.int64)
    return Scenario(
        scenario_id=recording.scenario_id,
        timestamps_s=_timestamps(steps),
        current_index=recording.current_index,
        sdc_index=0,
        tracks=tracks,
        map=road,
        signals=signals,
        tracks_to_predict=np.asarray(recording.tracks_to_predict, np.int64),
        prediction_difficulty=np.zeros(len(recording.tracks_to_predict), np.int8),
        objects_of_interest=empty,
    )


def road_features(road: Road, frame: GlobalFrame) -> MapFeatures:
    """``road`` as the decoder reads the map features :func:`scenario_message` writes."""
    lanes = sorted(road.lanes.values(), key=lambda lane: lane.id)

    def points(lines: list[np.ndarray]) -> Ragged:
        return Ragged.from_lists(
            [np.column_stack([frame.points(p), np.zeros(len(p))]) for p in lines], (3,), np.float64
        )

    def rows(lists: list[list[tuple[int, ...]]], width: int) -> Ragged:
        return Ragged.from_lists([np.array(r, np.int64).reshape(-1, width) for r in lists],
                                 (width,), np.int64)  # fmt: skip

    def ids(lists: list[list[int]]) -> Ragged:
        return Ragged.from_lists([np.array(i, np.int64) for i in lists], (), np.int64)

    def boundary(lane: Any, side: tuple[int, int] | None) -> list[tuple[int, ...]]:
        return [] if side is None else [(0, len(lane.points) - 1, side[0], side[1])]

    def neighbour(lane: Any, other: int | None) -> list[tuple[int, ...]]:
        if other is None:
            return []
        return [(other, 0, len(lane.points) - 1, 0, len(road.lanes[other].points) - 1)]

    def polylines(features: list[tuple[int, int, np.ndarray]]) -> Polylines:
        return Polylines(
            ids=np.array([f[0] for f in features], np.int64),
            types=np.array([f[1] for f in features], np.int8),
            points=points([f[2] for f in features]),
        )

    signs = road.stop_signs
    return MapFeatures(
        lanes=Lanes(
            ids=np.array([lane.id for lane in lanes], np.int64),
            types=np.array([int(lane.type) for lane in lanes], np.int8),
            speed_limit_mps=np.array(
                [lane.speed_limit_mph * MPH_TO_MPS for lane in lanes], np.float32
            ),
            interpolating=np.array([lane.interpolating for lane in lanes], bool),
            polylines=points([lane.points for lane in lanes]),
            entry_lanes=ids([lane.entries for lane in lanes]),
            exit_lanes=ids([lane.exits for lane in lanes]),
            left_neighbors=rows([neighbour(lane, lane.left) for lane in lanes], 5),
            right_neighbors=rows([neighbour(lane, lane.right) for lane in lanes], 5),
            left_boundaries=rows([boundary(lane, lane.left_boundary) for lane in lanes], 4),
            right_boundaries=rows([boundary(lane, lane.right_boundary) for lane in lanes], 4),
        ),
        road_lines=polylines(road.lines),
        road_edges=polylines(road.edges),
        stop_signs=StopSigns(
            ids=np.array([sign[0] for sign in signs], np.int64),
            positions=np.array(
                [[*frame.points(sign[2][None])[0], 0.0] for sign in signs], np.float64
            ).reshape(-1, 3),
            lanes=ids([sign[1] for sign in signs]),
        ),
        crosswalks=polylines([(i, 0, polygon) for i, polygon in road.crosswalks]),
        speed_bumps=polylines([]),
        driveways=polylines([]),
    )
