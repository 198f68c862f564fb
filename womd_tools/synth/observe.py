"""What the AV observes of its scene: what the cache's window at a step holds
(:mod:`womd_tools.behaviour.observation`: the nearest ``num_agents`` agents it sees, the
signals, a red or amber stop line), and those agents' reactive rollouts under AV scripts,
as the cost features charge them."""

from __future__ import annotations

import numpy as np

from womd_tools.behaviour.features import Traffic, with_obstacles
from womd_tools.behaviour.observation import STOP_LINE_SIZE_M, nearest_agents
from womd_tools.behaviour.observation import stop_line as line_ahead
from womd_tools.synth import pedestrians
from womd_tools.synth.roads import SPACING
from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S


def observed(scene: Scene, t: int) -> tuple[np.ndarray, np.ndarray]:
    """The agents the cache's window at ``t`` holds (:mod:`~womd_tools.behaviour.observation`):
    vehicle slots and pedestrian indices, nearest first."""
    st, cfg = scene.state, scene.cfg
    n = st.s.shape[1]
    xy_now, _ = scene.pose(st)
    walkers_now = pedestrians.shown(scene.walkers, scene.walking, t * STEP_S)[0]
    positions = np.vstack([xy_now[0], pedestrians.positions(scene.walkers, scene.walking)[0]])
    seen = np.concatenate([st.active[0], walkers_now]) & ~scene.hidden[:, t]
    distance = np.linalg.norm(positions - positions[0], axis=-1)
    seen &= distance <= min(cfg.view_radius_m, cfg.observation.max_distance_m)
    seen[0] = False
    picked = nearest_agents(distance[None], seen[None], cfg.observation.num_agents)[0]
    picked = picked[picked >= 0]
    return picked[picked < n], picked[picked >= n] - n


def stop_line(scene: Scene, t: int, route: int) -> tuple[np.ndarray, float] | None:
    """The red or amber stop line ahead on the AV's route now, as the cache's route
    channels give it (a flagged waypoint whose lane's signal is red or amber)."""
    st, table = scene.state, scene.table
    xy = table.xy[route]
    signal = np.zeros(len(xy), np.int64)
    stop = np.zeros(len(xy), bool)
    for k, lane in enumerate(table.signal_lane.tolist()):
        at = table.offset[route, lane]
        if np.isnan(at):
            continue
        point = min(round((at + table.lane_length[lane]) / SPACING), len(xy) - 1)
        stop[point], signal[point] = True, scene.signal_per_lane[t, k]
    ahead = float(st.s[0, 0] + scene.drivers.length[0] / 2)
    return line_ahead(xy, np.ones(len(xy), bool), signal, stop, ahead)


def observed_traffic(
    scene: Scene, t: int, route: int, script: tuple[np.ndarray, ...]
) -> tuple[Traffic, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the features charge under each AV script: the observed vehicles' and
    pedestrians' reactive rollouts and a red or amber stop line (the traffic's agents in
    that order); the AV's own ``(M, K, 2)`` positions and headings under the scripts;
    the observed vehicle slots and pedestrians."""
    m, steps = script[0].shape
    world = scene.rollouts(script, t)
    cars, peds = observed(scene, t)
    rows = np.searchsorted(world.agents, cars)  # every observed car is within the rollouts
    size = np.concatenate(
        [
            np.stack([scene.drivers.length[cars], scene.drivers.width[cars]], axis=-1),
            np.full((len(peds), 2), pedestrians.SIZE_M),
        ]
    )
    traffic = Traffic(
        xy=np.concatenate([world.xy[:, rows], world.ped_xy[:, peds]], axis=1)[:, None],
        heading=np.concatenate([world.heading[:, rows], np.zeros((m, len(peds), steps))], axis=1)[
            :, None
        ],
        valid=np.concatenate([world.valid[:, rows], world.ped_shown[:, peds]], axis=1)[:, None],
        size=np.broadcast_to(size[None], (m, *size.shape)),
        probability=np.ones((m, 1)),
    )
    traffic = with_obstacles(traffic, *_stop_line_obstacle(scene, t, route, steps))
    return traffic, world.xy[:, 0], world.heading[:, 0], cars, peds


def _stop_line_obstacle(scene: Scene, t: int, route: int, steps: int) -> tuple[np.ndarray, ...]:
    """A red or amber stop line on the route now, held over the horizon as a stopped
    obstacle under every proposal (none when there is none): ``(X, T, 2)`` positions,
    ``(X, T)`` headings and validity, ``(X, 2)`` sizes."""
    line = stop_line(scene, t, route)
    if line is None:
        return (
            np.zeros((0, steps, 2)),
            np.zeros((0, steps)),
            np.zeros((0, steps), bool),
            np.zeros((0, 2)),
        )
    centre, line_heading = line
    return (
        np.tile(centre, (1, steps, 1)),
        np.full((1, steps), line_heading),
        np.ones((1, steps), bool),
        np.array([STOP_LINE_SIZE_M]),
    )
