"""A synthetic :class:`Recording` as a genuine WOMD ``Scenario`` proto.

Each scenario is placed in its own global frame (a random rotation and an offset of a few
kilometres, as WOMD's coordinates are), so that nothing downstream can lean on the road's
construction frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from womd_tools.geometry import wrap_angle
from womd_tools.scenario.protos import scenario_pb2
from womd_tools.synth.roads import Road
from womd_tools.synth.world import Recording
from womd_tools.timing import STEP_S


def _frame(rng: np.random.Generator) -> tuple[float, np.ndarray]:
    return float(rng.uniform(-np.pi, np.pi)), rng.uniform(-5000.0, 5000.0, 2)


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
    theta, shift = _frame(rng)
    message = pb.Scenario(scenario_id=recording.scenario_id)
    steps = recording.x.shape[1]
    message.timestamps_seconds.extend((np.arange(steps) * STEP_S).round(6).tolist())
    message.current_time_index = recording.current_index
    xy = _to_global(np.stack([recording.x, recording.y], axis=-1).reshape(-1, 2), theta, shift)
    x, y = xy.reshape((*recording.x.shape, 2)).transpose(2, 0, 1)
    heading = wrap_angle(recording.heading + theta)
    c, s = np.cos(theta), np.sin(theta)
    vx = c * recording.vx - s * recording.vy
    vy = s * recording.vx + c * recording.vy
    ids = rng.choice(np.arange(100, 100 + 20 * len(x)), size=len(x), replace=False)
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
    road = recording.road
    stop_points = {
        lane_id: _to_global(road.lanes[int(lane_id)].points[-1][None], theta, shift)[0]
        for lane_id in recording.signal_lanes.tolist()
    }
    for t in range(steps):
        frame = message.dynamic_map_states.add()
        for k, lane_id in enumerate(recording.signal_lanes.tolist()):
            state = frame.lane_states.add(
                lane=int(lane_id), state=int(recording.signal_states[t, k])
            )
            state.stop_point.x, state.stop_point.y = stop_points[lane_id].tolist()
    _map_features(message, road, theta, shift)
    return message
