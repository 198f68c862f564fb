"""Reactive traffic: lane following with IDM, MOBIL-style lane changes, signals, yielding.

Every vehicle drives a route (a lane sequence of the road) at arc length ``s`` with a lateral
offset ``d`` that is non-zero only while it changes lanes. The state carries a leading batch
axis ``M`` so that the AV can roll the same world forward under each of its candidate
behaviours at once; the real world is the batch of one.

Who reacts to whom (the part the method needs): a follower's IDM leader is whoever occupies
its lanes ahead, the AV included, so followers brake when the AV brakes or cuts in; a vehicle
on a yielding lane (an on-ramp, a permissive left turn) stops short of the conflict point
while a priority vehicle, the AV included, would reach it within ``gap_s`` of its own arrival,
so it goes or waits depending on what the AV does; vehicles stop for red (and for amber when
they can) and for pedestrians on crosswalks ahead, who in turn wait for a gap in the
traffic, the AV included (:mod:`womd_tools.synth.pedestrians`). Drivers may differ in their
accepted gap, politeness and cut-in anticipation (:class:`Drivers`, drawn per driver), and
one who does not let others in counts a vehicle straddling the line only in the lane it is
centred in and speeds up while one ahead moves towards its lane (``closing_in``).

Each agent follows (IDM) the nearest of: its leader on its lanes, whoever is right in front
on any lane, and the stopped obstacles the rules put before it (red and amber stop lines,
occupied crosswalks, conflicts where priority traffic is due); then lane changes are
decided (MOBIL, a tenth of the agents each step) and the motion is integrated. The step is
compiled, with the pedestrians' and the loop over steps, in
:mod:`womd_tools.synth.kernels`; this module holds the data it runs on. The named tuples
below go into the compiled code as they are.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from womd_tools.geometry import resample
from womd_tools.synth import kernels
from womd_tools.synth.config import Rules
from womd_tools.synth.kernels import LOOKAHEAD_M
from womd_tools.synth.roads import SPACING, Road


class RouteTable(NamedTuple):
    """The road's routes as uniform arrays; lanes are addressed by position ``0..L-1``."""

    lane_ids: np.ndarray  # (L,) lane id of each position
    lane_length: np.ndarray  # (L,)
    speed_limit: np.ndarray  # (L,) m/s
    left: np.ndarray  # (L,) neighbour position or -1
    right: np.ndarray
    xy: np.ndarray  # (R, P, 2) every SPACING metres
    heading: np.ndarray  # (R, P)
    length: np.ndarray  # (R,)
    lanes: np.ndarray  # (R, Q) lane positions in order, -1 padding
    lane_start: np.ndarray  # (R, Q) arc where each lane starts, +inf padding
    offset: np.ndarray  # (R, L) arc where lane l starts in route r, NaN if absent
    change: np.ndarray  # (R, Q, 2) route to change into (left, right) or -1
    signal_lane: np.ndarray  # (S,) positions of signal-controlled lanes
    signal_phase: np.ndarray  # (S,)

    @classmethod
    def build(cls, road: Road) -> RouteTable:
        ids = sorted(road.lanes)
        pos = {lane_id: i for i, lane_id in enumerate(ids)}
        lanes = [road.lanes[i] for i in ids]
        lane_length = np.array([lane.length for lane in lanes])
        routes = [[pos[i] for i in r] for r in road.routes]
        geometry = []
        for r in routes:
            pts = np.vstack([lanes[r[0]].points] + [lanes[p].points[1:] for p in r[1:]])
            geometry.append(resample(pts, SPACING))
        p_max = max(len(g) for g in geometry) + 2 * int(LOOKAHEAD_M / SPACING)
        n_r, q_max = len(routes), max(len(r) for r in routes)
        xy = np.zeros((n_r, p_max, 2))
        for k, g in enumerate(geometry):
            tail = g[-1] - g[-2]
            tail /= np.linalg.norm(tail)
            extra = g[-1] + np.arange(1, p_max - len(g) + 1)[:, None] * SPACING * tail
            xy[k] = np.vstack([g, extra])
        heading = np.unwrap(
            np.arctan2(np.gradient(xy[..., 1], axis=1), np.gradient(xy[..., 0], axis=1)), axis=1
        )
        lane_pos = np.full((n_r, q_max), -1, np.int64)
        lane_start = np.full((n_r, q_max), np.inf)
        offset = np.full((n_r, len(ids)), np.nan)
        for k, r in enumerate(routes):
            starts = np.concatenate([[0.0], np.cumsum(lane_length[r])[:-1]])
            lane_pos[k, : len(r)] = r
            lane_start[k, : len(r)] = starts
            offset[k, r] = starts
        left = np.array([pos.get(lane.left, -1) if lane.left else -1 for lane in lanes])
        right = np.array([pos.get(lane.right, -1) if lane.right else -1 for lane in lanes])
        change = np.full((n_r, q_max, 2), -1, np.int64)
        for k, r in enumerate(routes):
            for q, lane in enumerate(r):
                if not lanes[lane].lane_change:
                    continue
                for side, beside in enumerate((left, right)):
                    target = beside[lane]
                    if target < 0:
                        continue
                    # The route through the neighbour lane that stays beside this one longest.
                    best, best_run = -1, 0
                    for j, other in enumerate(routes):
                        if target not in other:
                            continue
                        at = other.index(target)
                        run = 0
                        while (
                            q + run < len(r)
                            and at + run < len(other)
                            and beside[r[q + run]] == other[at + run]
                        ):
                            run += 1
                        if run > best_run:
                            best, best_run = j, run
                    change[k, q, side] = best
        signal = [(pos[lane.id], lane.phase) for lane in lanes if lane.phase is not None]
        return cls(
            lane_ids=np.array(ids),
            lane_length=lane_length,
            speed_limit=np.array([lane.speed_limit_mps for lane in lanes]),
            left=left,
            right=right,
            xy=xy,
            heading=heading,
            length=np.array([lane_length[r].sum() for r in routes]),
            lanes=lane_pos,
            lane_start=lane_start,
            offset=offset,
            change=change,
            signal_lane=np.array([s for s, _ in signal], np.int64),
            signal_phase=np.array([p for _, p in signal], np.int64),
        )

    def lane_index(self, route: np.ndarray, s: np.ndarray) -> np.ndarray:
        """Index ``q`` into ``lanes[route]`` of the lane at arc ``s``."""
        starts = self.lane_start[route]  # (..., Q)
        q: np.ndarray = np.maximum((starts <= s[..., None]).sum(axis=-1) - 1, 0)
        return q

    def pose(
        self, route: np.ndarray, s: np.ndarray, d: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Global x, y and path heading at (route, s, d), any shape (the compiled step's
        ``kernels.poses``)."""
        route, s, d = np.broadcast_arrays(route, s, d)

        def row(x: np.ndarray, dtype: type) -> np.ndarray:
            return np.ascontiguousarray(x, dtype).reshape(1, -1)

        still = np.zeros((1, s.size))
        xy, h, _ = kernels.poses(
            self.xy, self.heading, row(route, np.int64), row(s, float), row(d, float), still,
            still, SPACING,
        )  # fmt: skip
        return xy.reshape(*s.shape, 2), h.reshape(s.shape)


class Drivers(NamedTuple):
    """Per agent constants ``(A,)``."""

    length: np.ndarray
    width: np.ndarray
    speed_factor: np.ndarray  # desired speed as a share of the lane's limit
    headway_s: np.ndarray
    min_gap_m: np.ndarray
    max_accel: np.ndarray
    comfort_decel: np.ndarray
    # bool: cyclists do not change lanes by MOBIL, nor the AV (slot 0, moved by its plan)
    can_change: np.ndarray
    # The traits that make drivers react differently (drawn per driver, Rules says how):
    gap_s: np.ndarray  # at a conflict it waits while priority traffic is due this much sooner
    politeness: np.ndarray  # MOBIL's weight of the new follower's braking
    anticipation_s: np.ndarray  # it follows a vehicle cutting in this long before it is in
    lets_in: np.ndarray  # bool: False, it closes the gap on a vehicle changing in front of it


class RuleValues(NamedTuple):
    """:class:`Rules` as the compiled step reads them (the per-driver ones are in
    :class:`Drivers`)."""

    amber_decel: float
    crosswalk_radius_m: float
    crosswalk_anticipation_s: float
    yield_decel: float
    pedestrian_gap_s: float
    pedestrian_max_wait_s: float
    change_threshold: float
    safe_decel: float

    @classmethod
    def of(cls, rules: Rules) -> RuleValues:
        return cls(*(float(getattr(rules, name)) for name in cls._fields))


def take_drivers(drivers: Drivers, index: np.ndarray) -> Drivers:
    """The constants of the agents ``index`` (any shape), as arrays of that shape."""
    return Drivers(*(field[index] for field in drivers))
