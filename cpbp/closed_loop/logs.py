"""Closed loop on logged scenes (WOMD records, or any prepared folder's sources): the AV is
driven by a window driver (:mod:`cpbp.closed_loop.drivers`) from its logged state at a
window's current step; the other agents are replayed from the log, or driven by IDM along
their logged paths (``agents="idm"``).

Every ``replan_s`` the driver sees the window the cache would hold of the scene now
(:meth:`LogWorld.scenario_now` built by :func:`cpbp.closed_loop.loop.window_now` with the
settings of the cache it learned from):

- history: the last ``T_h`` steps as they were driven (the AV's simulated states, the
  others' logged or IDM states);
- the AV's future is its *mission*, the path it drove in the log, from the point nearest
  its position now, at its current speed, continued along the path's last heading past
  the log's end. The maps stage picks the reference route from it, as from a logged
  future; the driver sees no logged speed profile;
- the others' futures are their logged ones: what playback agents will do, which
  :class:`~cpbp.planning.predictors.LoggedFuturePredictor` reads (the oracle here).

The driver's chosen proposal is executed for ``replan_s``: the AV takes its poses and
speeds step by step. The log's AV itself (``driver=None``) is the reference every
human-likeness metric compares against.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from cpbp.closed_loop.drivers import WindowDriver
from cpbp.closed_loop.idm import IdmAgents, logged_path
from cpbp.closed_loop.loop import Decision, LoopConfig, Window, decide_on_window, drive
from cpbp.planning.predictors import LoggedFuturePredictor, Predictor
from womd_tools.behaviour.frenet import Proposals
from womd_tools.cache.window import WindowSettings
from womd_tools.geometry import arc_at_nearest, from_frame, point_at_arc, wrap_angle
from womd_tools.scenario.enums import ObjectType, SignalState
from womd_tools.scenario.types import Scenario, SignalStates, Tracks
from womd_tools.timing import STEP_S

AGENT_MODES = ("log", "idm")
STANDING_MPS = 0.5  # an AV slower than this keeps its heading


@dataclass
class LogWorld:
    """One run on a logged scene: every agent's states over the log's steps (the log's up
    to ``start_step``, then as driven; the AV is track ``av``)."""

    scenario: Scenario
    start_step: int
    end_step: int
    loop: LoopConfig
    settings: WindowSettings
    agents: str  # how the others drive: AGENT_MODES
    xy: np.ndarray  # (A, T, 2)
    heading: np.ndarray  # (A, T)
    speed: np.ndarray  # (A, T)
    valid: np.ndarray  # (A, T)
    driven: np.ndarray  # (A, T) the states the loop made (the rest are the log's)
    size: np.ndarray  # (A, 2) length and width (:func:`sizes`)
    decisions: list[Decision] = field(default_factory=list)
    followers: IdmAgents | None = None  # agents="idm"
    script: tuple[np.ndarray, ...] | None = None  # the AV's chosen path, speeds, headings
    since: int = 0  # its steps driven

    @property
    def av(self) -> int:
        return self.scenario.sdc_index

    @property
    def pedestrian(self) -> np.ndarray:
        walking: np.ndarray = self.scenario.tracks.types == ObjectType.PEDESTRIAN
        return walking

    def lines(self) -> list[np.ndarray]:
        """The lane centres, for pictures."""
        lines: list[np.ndarray] = [line[:, :2] for line in self.scenario.map.lanes.polylines]
        return lines

    # --- the closed loop's world ---------------------------------------------------------

    def decide(self, driver: WindowDriver, t: int) -> Decision:
        return decide_on_window(self, driver, t)

    def oracle(self, window: Window, t: int) -> Predictor:
        return LoggedFuturePredictor()

    def follow(self, window: Window, t: int, choice: int, proposals: Proposals) -> None:
        self.script, self.since = _global_script(self, t, choice, proposals), 0

    def step(self, t: int) -> None:
        if self.script is not None:
            xy, heading, v = (part[self.since] for part in self.script)
            self.xy[self.av, t + 1], self.heading[self.av, t + 1] = xy, heading
            self.speed[self.av, t + 1] = v
            self.valid[self.av, t + 1] = self.driven[self.av, t + 1] = True
            self.since += 1
        if self.followers is not None:
            self.followers.step(t)

    def scenario_now(self, t: int) -> Scenario:
        return _scenario_now(self, t)


def sizes(tracks: Tracks, t: int) -> np.ndarray:
    """``(A, 2)`` each agent's length and width at step ``t``, the median over its log
    where it is not valid then."""
    out = np.stack([tracks.length[:, t], tracks.width[:, t]], axis=1).astype(float)
    for a in np.flatnonzero(~tracks.valid[:, t]):
        seen = tracks.valid[a]
        if seen.any():
            out[a] = np.median(tracks.length[a, seen]), np.median(tracks.width[a, seen])
    return out


def replay(
    scenario: Scenario,
    start_step: int,
    driver: WindowDriver | None,
    settings: WindowSettings,
    loop: LoopConfig | None = None,
    agents: str = "log",
) -> LogWorld:
    """``scenario`` from ``start_step`` for ``loop.duration_s`` (cut where the log ends),
    the AV driven by ``driver`` (None: its log), the others as ``agents`` says."""
    loop = loop or LoopConfig(duration_s=5.0)
    if agents not in AGENT_MODES:
        raise ValueError(f"agents must be one of {AGENT_MODES}, got {agents!r}")
    tracks = scenario.tracks
    history = settings.windows.history_steps
    last = scenario.num_steps - 1
    if not history - 1 <= start_step < last:
        raise ValueError(
            f"{scenario.scenario_id}: start step {start_step} outside [{history - 1}, {last}) "
            f"(the cache's {history} steps of history, one step to drive)"
        )
    if not tracks.valid[scenario.sdc_index, start_step]:
        raise ValueError(f"{scenario.scenario_id}: the AV is not valid at step {start_step}")
    if loop.replan_steps > settings.windows.future_steps:
        raise ValueError(f"replan_s {loop.replan_s} is longer than a proposal's horizon")
    run = LogWorld(
        scenario,
        start_step,
        min(start_step + loop.steps, last),
        loop,
        settings,
        agents,
        xy=np.stack([tracks.x, tracks.y], -1).astype(float),
        heading=tracks.heading.astype(float),
        speed=np.hypot(tracks.vx, tracks.vy).astype(float),
        valid=tracks.valid.copy(),
        driven=np.zeros(tracks.valid.shape, bool),
        size=sizes(tracks, start_step),
    )
    if driver is None and agents == "log":
        return run  # the log itself
    run.followers = IdmAgents(run) if agents == "idm" else None
    drive(run, driver)
    return run


def _global_script(
    run: LogWorld, t: int, choice: int, proposals: Proposals
) -> tuple[np.ndarray, ...]:
    """What the AV does from step ``t + 1`` under the chosen proposal, in the scene's frame:
    it travels the proposal's speeds along the polyline from its own position now through
    the proposal's points, with the proposal's headings. The proposals start from the AV's
    projection on its reference route, up to a waypoint spacing away; taking their points
    literally would move a standing AV by that much in one step."""
    x0, y0 = run.xy[run.av, t]
    h = run.heading[run.av, t]
    local = proposals.xy[0, choice]  # (T, 2) AV frame at t
    points = np.stack(from_frame(local[:, 0], local[:, 1], x0, y0, h), -1)
    speed = proposals.speed[0, choice]
    travelled = np.cumsum(speed) * STEP_S
    xy, _ = point_at_arc(np.vstack([[x0, y0], points]), travelled)
    # the proposal's headings, but kept while the AV (nearly) stands: a standing
    # proposal's heading is ill-defined (a tiny sideways drift of the path turns it)
    heading = wrap_angle(proposals.heading[0, choice] + h)
    last = float(h)
    for k in range(len(heading)):
        if speed[k] < STANDING_MPS:
            heading[k] = last
        last = float(heading[k])
    return xy, heading, speed


# --- a window driver's view: the scene now -----------------------------------------


def _mission(run: LogWorld, t: int, horizon: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The AV's mission (module docstring): ``(horizon, 2)`` points, headings, speed."""
    path = logged_path(run.scenario.tracks, run.av)
    v = max(float(run.speed[run.av, t]), 1.0)
    s = arc_at_nearest(path, run.xy[run.av, t]) + v * STEP_S * np.arange(1, horizon + 1)
    xy, heading = point_at_arc(path, s)
    return xy, heading, v


def _scenario_now(run: LogWorld, t: int) -> Scenario:
    """The scene's last ``T_h`` steps as driven and the next ``T_f`` (the AV's mission, the
    others' logged futures, invalid past the log), as a scenario of ``T_h + T_f`` steps."""
    base, tracks = run.scenario, run.scenario.tracks
    w = run.settings.windows
    history, horizon = w.history_steps, w.future_steps
    n = history + horizon
    log_steps = np.arange(t - history + 1, t + horizon + 1)
    inside = log_steps < base.num_steps
    at = np.minimum(log_steps, base.num_steps - 1)

    def window(values: np.ndarray) -> np.ndarray:
        out = values[:, at].copy()
        out[:, ~inside] = 0
        return out

    xy, heading, speed = window(run.xy), window(run.heading), window(run.speed)
    valid = window(run.valid).astype(bool)
    # the log's velocities, the driven states' from their speeds and headings
    driven = window(run.driven).astype(bool)
    vx = np.where(driven, speed * np.cos(heading), window(tracks.vx))
    vy = np.where(driven, speed * np.sin(heading), window(tracks.vy))
    heading = np.where(driven, heading, window(tracks.heading))  # the log's, bit for bit
    av = run.av
    mission, mission_heading, v = _mission(run, t, horizon)
    xy[av, history:], heading[av, history:] = mission, mission_heading
    vx[av, history:], vy[av, history:] = v * np.cos(mission_heading), v * np.sin(mission_heading)
    valid[av, history:] = True
    new_tracks = dataclasses.replace(
        tracks,
        x=xy[..., 0],
        y=xy[..., 1],
        z=window(tracks.z),
        length=window(tracks.length),
        width=window(tracks.width),
        height=window(tracks.height),
        heading=heading.astype(np.float32),
        vx=vx.astype(np.float32),
        vy=vy.astype(np.float32),
        valid=valid,
    )
    signals = base.signals
    states = signals.states[at].copy()
    observed = signals.observed[at].copy()
    states[~inside], observed[~inside] = SignalState.UNKNOWN, False
    return dataclasses.replace(
        base,
        timestamps_s=np.arange(n) * STEP_S,
        current_index=history - 1,
        tracks=new_tracks,
        signals=SignalStates(signals.lane_ids, states, signals.stop_points, observed),
    )
