"""The other agents of log replay driven by IDM (``report.agents=idm``): each vehicle and
cyclist valid at the start and moving in its log follows its logged path behind the nearest
agent ahead (the AV included), so that an AV that brakes is not driven into by a log that
cannot see it."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from womd_tools.geometry import arc_at_nearest, point_at_arc, to_frame
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import Tracks
from womd_tools.timing import STEP_S

if TYPE_CHECKING:
    from cpbp.closed_loop.logs import LogWorld

# IDM along a logged path (Treiber's parameters, the ones cpbp.planning.baselines uses)
IDM_ACCEL, IDM_BRAKE, IDM_HEADWAY_S, IDM_GAP_M = 1.5, 2.0, 1.5, 2.0
LEADER_LATERAL_M = 1.8  # an agent ahead within this of one's heading line leads it
IDM_MOVING_MPS = 0.5  # agents whose logged speed never exceeds this stay on their log


def logged_path(tracks: Tracks, agent: int) -> np.ndarray:
    """``(P, 2)`` the agent's valid logged positions, repeated points dropped."""
    xy: np.ndarray = np.stack([tracks.x[agent], tracks.y[agent]], -1)[tracks.valid[agent]]
    if len(xy) < 2:
        return xy
    keep = np.concatenate([[True], np.linalg.norm(np.diff(xy, axis=0), axis=-1) > 1e-3])
    out: np.ndarray = xy[keep]
    return out


class IdmAgents:
    """Vehicles and cyclists valid at the start step, moving in the log, follow their
    logged path with IDM behind the nearest agent ahead (the AV included), straight on past
    the path's end; the rest keep their logged states."""

    def __init__(self, run: LogWorld) -> None:
        tracks, t = run.scenario.tracks, run.start_step
        fastest = run.speed.max(axis=1, where=run.valid, initial=0.0)  # its logged top speed
        moving = fastest > IDM_MOVING_MPS
        kinds = np.isin(tracks.types, [ObjectType.VEHICLE, ObjectType.CYCLIST])
        chosen = tracks.valid[:, t] & moving & kinds
        chosen[run.av] = False
        self.run = run
        paths = {int(a): logged_path(tracks, int(a)) for a in np.flatnonzero(chosen)}
        self.paths = [p for p in paths.values() if len(p) >= 2]  # a path to follow
        self.agents = np.array([a for a, p in paths.items() if len(p) >= 2], np.int64)
        self.s = np.array(
            [arc_at_nearest(p, run.xy[a, t]) for a, p in zip(self.agents, self.paths, strict=True)]
        )
        self.desired = fastest[self.agents]

    def step(self, t: int) -> None:
        run, agents = self.run, self.agents
        if not len(agents):
            return
        size = run.size
        v = run.speed[agents, t]
        xy, heading = run.xy[agents, t], run.heading[agents, t]
        lon, lat = to_frame(  # (n, A): every agent seen from each follower
            run.xy[None, :, t, 0], run.xy[None, :, t, 1],
            xy[:, None, 0], xy[:, None, 1], heading[:, None],
        )  # fmt: skip
        gap = lon - (size[None, :, 0] + size[agents, 0, None]) / 2
        ahead = run.valid[None, :, t] & (lon > 0) & (np.abs(lat) < LEADER_LATERAL_M)
        ahead[np.arange(len(agents)), agents] = False
        gap = np.where(ahead, gap, np.inf)
        leader = np.argmin(gap, axis=1)
        lead_gap = gap[np.arange(len(agents)), leader]
        lead_v = np.where(np.isfinite(lead_gap), run.speed[leader, t], v)
        star = IDM_GAP_M + np.maximum(
            v * IDM_HEADWAY_S + v * (v - lead_v) / (2 * np.sqrt(IDM_ACCEL * IDM_BRAKE)), 0.0
        )
        interaction = np.where(np.isfinite(lead_gap), (star / np.maximum(lead_gap, 0.5)) ** 2, 0.0)
        accel = IDM_ACCEL * (1 - (v / np.maximum(self.desired, 1.0)) ** 4 - interaction)
        v_next = np.maximum(v + np.clip(accel, -8.0, IDM_ACCEL) * STEP_S, 0.0)
        self.s = self.s + v_next * STEP_S
        for k, agent in enumerate(agents.tolist()):  # past its path's end: straight on
            point, h = point_at_arc(self.paths[k], self.s[k : k + 1])
            run.xy[agent, t + 1], run.heading[agent, t + 1] = point[0], h[0]
            run.speed[agent, t + 1] = v_next[k]
            run.valid[agent, t + 1] = run.driven[agent, t + 1] = True
