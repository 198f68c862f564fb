"""Invariants every decoded :class:`Scenario` satisfies; a breach raises ValidationError.

What is checked here is what downstream code indexes or does arithmetic with. Dangling lane
ids (an exit lane outside the cropped map) are not errors: they occur in cropped maps and
downstream code treats them as missing links; :func:`dangling_lane_links` counts them.
"""

from __future__ import annotations

import numpy as np

from womd_tools.errors import ValidationError
from womd_tools.scenario.enums import NeighborField, ObjectType
from womd_tools.scenario.source import Source
from womd_tools.scenario.types import Lanes, Ragged, Scenario


def validate_scenario(scenario: Scenario, source: Source) -> None:
    """Raises :class:`ValidationError` naming the first broken invariant."""
    for problem in _problems(scenario):
        raise source.error(ValidationError, f"scenario {scenario.scenario_id!r}: {problem}")


def _problems(s: Scenario) -> list[str]:
    num_steps = s.num_steps
    tracks = s.tracks
    problems: list[str] = []
    if num_steps == 0:
        return ["no timestamps"]
    if not np.all(np.isfinite(s.timestamps_s)) or np.any(np.diff(s.timestamps_s) <= 0):
        problems.append("timestamps are not finite and strictly increasing")
    if not 0 <= s.current_index < num_steps:
        problems.append(f"current_time_index {s.current_index} outside [0, {num_steps})")
    if tracks.num_tracks == 0:
        return [*problems, "no tracks"]
    if not 0 <= s.sdc_index < tracks.num_tracks:
        problems.append(f"sdc_track_index {s.sdc_index} outside [0, {tracks.num_tracks})")
    bad_predict = s.tracks_to_predict[
        (s.tracks_to_predict < 0) | (s.tracks_to_predict >= tracks.num_tracks)
    ]
    if bad_predict.size:
        problems.append(f"tracks_to_predict index {int(bad_predict[0])} out of range")
    duplicate = _first_duplicate(tracks.ids)
    if duplicate is not None:
        problems.append(f"duplicate track id {duplicate}")
    if np.any((tracks.types < 0) | (tracks.types > max(ObjectType))):
        problems.append("unknown object type")
    for name in ("x", "y", "z", "length", "width", "height", "heading", "vx", "vy"):
        values = getattr(tracks, name)[tracks.valid]
        if not np.all(np.isfinite(values)):
            problems.append(f"non-finite {name} in a valid track state")
            break
    problems += _map_problems(s)
    if s.signals.states.shape[0] != num_steps:
        problems.append(
            f"{s.signals.states.shape[0]} dynamic map states for {num_steps} timestamps"
        )
    return problems


# WOMD samples map polylines every 0.5 m: 250,000 points are 125 km, far beyond any real
# feature; a record holding more is refused (quarantined) rather than let the maps stage
# allocate per point (a 2 M-point lane took over 1 GiB there).
MAX_FEATURE_POINTS = 250_000


def _map_problems(s: Scenario) -> list[str]:
    problems: list[str] = []
    m = s.map
    groups: dict[str, Ragged] = {
        "lane": m.lanes.polylines,
        "road_line": m.road_lines.points,
        "road_edge": m.road_edges.points,
        "crosswalk": m.crosswalks.points,
        "speed_bump": m.speed_bumps.points,
        "driveway": m.driveways.points,
    }
    for kind, points in groups.items():
        if not np.all(np.isfinite(points.values)):
            problems.append(f"non-finite coordinates in a {kind} polyline")
        if np.any(points.lengths == 0):
            problems.append(f"a {kind} has no points")
        if points.lengths.size and int(points.lengths.max()) > MAX_FEATURE_POINTS:
            problems.append(
                f"a {kind} has {int(points.lengths.max())} points, above the bound of "
                f"{MAX_FEATURE_POINTS} (125 km at WOMD's 0.5 m spacing)"
            )
    all_ids = np.concatenate(
        [
            m.lanes.ids,
            m.road_lines.ids,
            m.road_edges.ids,
            m.stop_signs.ids,
            m.crosswalks.ids,
            m.speed_bumps.ids,
            m.driveways.ids,
        ]
    )
    duplicate = _first_duplicate(all_ids)
    if duplicate is not None:
        problems.append(f"duplicate map feature id {duplicate}")
    problems += _neighbor_range_problems(m.lanes)
    return problems


def _first_duplicate(ids: np.ndarray) -> int | None:
    ordered = np.sort(ids)
    repeats = ordered[1:][ordered[1:] == ordered[:-1]]
    return int(repeats[0]) if repeats.size else None


def _neighbor_range_problems(lanes: Lanes) -> list[str]:
    """Neighbour index ranges must lie inside both polylines (where the neighbour exists)."""
    sizes = dict(zip(lanes.ids.tolist(), lanes.polylines.lengths.tolist(), strict=True))
    for side, table in (("left", lanes.left_neighbors), ("right", lanes.right_neighbors)):
        owner = np.repeat(np.arange(len(table)), table.lengths)
        own_size = lanes.polylines.lengths[owner]
        rows = table.values
        own_start, own_end = rows[:, NeighborField.SELF_START], rows[:, NeighborField.SELF_END]
        bad = (own_start < 0) | (own_start > own_end) | (own_end >= own_size)
        other_size = np.asarray(
            [sizes.get(int(i), -1) for i in rows[:, NeighborField.FEATURE_ID]], dtype=np.int64
        )
        start, end = rows[:, NeighborField.NEIGHBOR_START], rows[:, NeighborField.NEIGHBOR_END]
        bad |= (other_size >= 0) & ((start < 0) | (start > end) | (end >= other_size))
        if np.any(bad):
            k = int(np.flatnonzero(bad)[0])
            return [
                f"lane {int(lanes.ids[owner[k]])}: {side} neighbour "
                f"{int(rows[k, NeighborField.FEATURE_ID])} index range out of its polyline"
            ]
    return []


def dangling_lane_links(lanes: Lanes) -> int:
    """Entry, exit and neighbour ids that name no lane in this map."""
    links = np.concatenate(
        [
            lanes.entry_lanes.values,
            lanes.exit_lanes.values,
            lanes.left_neighbors.values[:, NeighborField.FEATURE_ID],
            lanes.right_neighbors.values[:, NeighborField.FEATURE_ID],
        ]
    )
    return int(np.count_nonzero(~np.isin(links, lanes.ids)))
