"""What a planner observes at its decision step: one model for the synthetic world's AV and
for the planning pipeline, so that the choices the world records can be explained by what
the cache holds.

- **Agents**: the ``N`` nearest other agents valid at the decision step within a maximum
  distance (:func:`nearest_agents`; the windows stage keeps the same slots).
- **Signals**: the states at the decision step, held over the horizon (a driver sees the
  light now, not its future phase).
- **Stop lines**: the first stop point along the reference route ahead of the AV's front
  whose lane's signal is red or amber now becomes a stopped obstacle across the lane
  (:func:`stop_line`), which the safety and headway features then charge; stop signs are
  not charged (the features have no "stop, then go").

Who is charged for a collision with an agent *behind* the AV in its lane is decided in
:mod:`womd_tools.behaviour.features` (the follower's), the same for both sides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from womd_tools.configs import check_ranges, within
from womd_tools.scenario.enums import SignalState

RED_OR_AMBER = (
    SignalState.STOP,
    SignalState.CAUTION,
    SignalState.ARROW_STOP,
    SignalState.ARROW_CAUTION,
)
STOP_LINE_SIZE_M = (1.0, 3.7)  # a thin obstacle one lane wide
STOP_LINE_BEYOND_M = 0.5  # its centre, past the stop point, so that its near edge is on it


@dataclass(frozen=True, slots=True)
class ObservationConfig:
    num_agents: int = within(1, 127, default=10)  # the windows stage's windows.num_agents
    # the windows stage's windows.max_distance_m
    max_distance_m: float = within(0, 1000, default=100.0, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)


def nearest_agents(distance: np.ndarray, eligible: np.ndarray, count: int) -> np.ndarray:
    """``(W, count)`` indices of the nearest ``eligible`` agents per row of ``distance``
    ``(W, A)``, nearest first, ties by index; -1 where fewer are eligible."""
    key = np.where(eligible, distance, np.inf)
    order = np.argsort(key, axis=1, kind="stable")[:, :count]
    chosen = np.take_along_axis(eligible, order, axis=1)
    picked = np.where(chosen, order, -1)
    padded: np.ndarray = np.pad(picked, ((0, 0), (0, count - picked.shape[1])), constant_values=-1)
    return padded


def arc_length(xy: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """``(P,)`` distance along waypoints ``(P, 2)`` from the first, over valid steps only."""
    step = np.linalg.norm(np.diff(xy, axis=0), axis=-1) * (valid[1:] & valid[:-1])
    arc: np.ndarray = np.concatenate([[0.0], np.cumsum(step)])
    return arc


def stop_line(
    xy: np.ndarray,
    valid: np.ndarray,
    signal_state: np.ndarray,
    stop_point: np.ndarray,
    ahead_of_arc_m: float,
) -> tuple[np.ndarray, float] | None:
    """The stopped obstacle for a red or amber stop line along one route, or None.

    ``xy`` ``(P, 2)`` waypoints, ``valid``, ``signal_state`` (of each waypoint's lane now)
    and ``stop_point`` ``(P,)``; only stop points whose arc length along the route is at
    least ``ahead_of_arc_m`` count (the AV's front). Returns the obstacle's centre and
    heading.
    """
    arc = arc_length(xy, valid)
    red = np.isin(signal_state, np.asarray(RED_OR_AMBER, dtype=np.int64))
    hits = np.flatnonzero(valid & stop_point & red & (arc >= ahead_of_arc_m))
    if len(hits) == 0:
        return None
    k = int(hits[0])
    after = min(k + 1, len(xy) - 1)
    before = max(k - 1, 0)
    direction = xy[after] - xy[before]
    heading = float(np.arctan2(direction[1], direction[0]))
    centre = xy[k] + STOP_LINE_BEYOND_M * np.array([np.cos(heading), np.sin(heading)])
    return centre, heading
