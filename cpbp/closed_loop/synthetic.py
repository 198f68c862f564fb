"""The reactive synthetic world as a closed loop's world: a driver decides for the AV every
``replan_s``, the AV executes the first second of its choice, the traffic and pedestrians
react, and the world's state, not a log, feeds the next decision.

The world's own planted-cost AV brings the scene to the start step (the world's loop,
``womd_tools.synth.loop``); from there :func:`cpbp.closed_loop.loop.drive` asks the driver:

- :class:`PlantedDriver` - the world's own AV (the reference): its proposals, the traffic
  rolled out under each, the planted cost, a max-ent draw;
- any driver of :mod:`cpbp.closed_loop.drivers` (the planner, every ranker) on the window
  the cache would hold of the world's state at that step: :meth:`SyntheticWorld.scenario_now`
  is the ``Scenario`` of the last 2 s as a sensor saw them (within the view radius, not
  occluded), built in memory exactly as its proto would decode
  (:func:`womd_tools.synth.proto.scenario_of`). The oracle it may ask is
  :class:`WorldRollouts`, the world's own rollouts under each of its proposals.

The planner sees no future: the window's AV future, from which the maps stage picks the
reference route, is the AV's mission, its current route ahead at its current speed; the
other agents' futures are invalid. The randomness of the traffic (arrivals) is drawn apart
from the AV's choices, so two drivers from the same start and seed meet the same traffic
until their choices make it react differently.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cpbp.closed_loop.loop import Decision, LoopConfig, Window, decide_on_window, drive
from cpbp.closed_loop.rollouts import WorldRollouts, scripts
from womd_tools.behaviour.features import maxent_probabilities
from womd_tools.behaviour.frenet import Proposals
from womd_tools.cache.window import WindowSettings
from womd_tools.geometry import wrap_angle
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import MapFeatures, Scenario
from womd_tools.synth import pedestrians
from womd_tools.synth.config import WorldConfig
from womd_tools.synth.driver import Commitment
from womd_tools.synth.loop import drive as drive_world
from womd_tools.synth.observe import stop_line
from womd_tools.synth.planted import PlantedDriver as PlantedAV
from womd_tools.synth.planted import Scored
from womd_tools.synth.proto import GlobalFrame, road_features, scenario_of
from womd_tools.synth.recording import Recording
from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S


@dataclass
class SyntheticWorld:
    """One closed-loop run in the synthetic world: the scene, what happened at every step
    so far (in the road's frame: vehicles first, then pedestrians), and the decisions."""

    scene: Scene
    planted: PlantedAV  # the world's own AV, drawing on its own generator
    layout: str
    start_step: int
    loop: LoopConfig
    settings: WindowSettings
    xy: np.ndarray  # (A, steps, 2)
    heading: np.ndarray  # (A, steps)
    speed: np.ndarray  # (A, steps)
    valid: np.ndarray  # (A, steps) in the scene
    route_offset: np.ndarray  # (steps,) the AV's lateral offset from its route's centre
    decisions: list[Decision] = field(default_factory=list)
    # at each step, the red or amber stop line ahead of the AV on its route (its centre)
    stop_lines: dict[int, np.ndarray] = field(default_factory=dict)
    scored_now: Scored | None = None  # the planted driver's weighing at the current decision
    plan: Commitment = field(default_factory=Commitment)  # what the AV follows
    # the scene's frame as its proto would place it, and its road there (built once)
    frame: GlobalFrame | None = None
    road: MapFeatures | None = None

    av = 0  # the AV's row

    @property
    def end_step(self) -> int:
        return self.start_step + self.loop.steps

    @property
    def vehicles(self) -> int:
        return int(self.scene.state.s.shape[1])

    @property
    def pedestrian(self) -> np.ndarray:
        return np.arange(self.xy.shape[0]) >= self.vehicles

    @property
    def size(self) -> np.ndarray:
        """``(A, 3)`` length, width, height: the vehicles' own, pedestrians 0.6 x 0.6 x
        1.75 m (the world's)."""
        drivers, n = self.scene.drivers, self.vehicles
        return np.vstack(
            [
                np.stack([drivers.length, drivers.width, np.full(n, 1.6)], axis=1),
                np.tile([[0.6, 0.6, 1.75]], (self.xy.shape[0] - n, 1)),
            ]
        )

    def lines(self) -> list[np.ndarray]:
        """The road's lane centres, for pictures."""
        return list(self.scene.table.xy)

    def record(self, t: int) -> None:
        scene, n = self.scene, self.vehicles
        xy, heading = scene.pose(scene.state)
        self.xy[:n, t], self.heading[:n, t] = xy[0], heading[0]
        self.speed[:n, t], self.valid[:n, t] = scene.state.v[0], scene.state.active[0]
        velocity = pedestrians.velocity(scene.walkers, scene.walking)[0]
        self.xy[n:, t] = pedestrians.positions(scene.walkers, scene.walking)[0]
        self.heading[n:, t] = np.arctan2(velocity[:, 1], velocity[:, 0])
        self.speed[n:, t] = np.hypot(velocity[:, 0], velocity[:, 1])
        self.valid[n:, t] = pedestrians.shown(scene.walkers, scene.walking, t * STEP_S)[0]
        self.route_offset[t] = scene.state.d[0, 0]
        line = stop_line(scene, t, int(scene.state.route[0, 0]))
        if line is not None:
            self.stop_lines[t] = line[0]

    # --- the closed loop's world ---------------------------------------------------------

    def decide(self, driver: Any, t: int) -> Decision:
        """``driver``'s decision (the planted driver's own, or a window driver's), stored
        with what the planted AV would weigh at the same state."""
        planted = self.scored_now = self.planted.scored(self.scene, t)
        if isinstance(driver, PlantedDriver):
            decision = driver.decide(self, t)
        else:
            decision = decide_on_window(self, driver, t)
        cfg = self.scene.cfg
        decision.planted_cost = planted.features @ cfg.weight_vector
        decision.planted_valid = planted.valid
        decision.planted_probabilities = planted_probabilities(cfg, planted.features, planted.valid)
        return decision

    def follow(self, window: Window, t: int, choice: int, proposals: Proposals) -> None:
        self.plan = Commitment(tuple(part[choice] for part in scripts(self, window, proposals)))

    def step(self, t: int) -> None:
        self.scene.tick(t, self.plan.target())
        self.record(t + 1)

    def oracle(self, window: Window, t: int) -> WorldRollouts:
        return WorldRollouts(self, window, t)

    def scenario_now(self, t: int) -> Scenario:
        """:meth:`recording_now` as the ``Scenario`` its proto would decode to."""
        recording = self.recording_now(t)
        if self.frame is None or self.road is None:  # the draws scenario_message would make
            self.frame = GlobalFrame.draw(np.random.default_rng(0), len(recording.x))
            self.road = road_features(self.scene.road, self.frame)
        return scenario_of(recording, self.frame, self.road)

    def recording_now(self, t: int) -> Recording:
        """The last 2 s as a sensor saw them (within the view radius, not occluded), the
        AV's mission (its route ahead at its current speed, along the lane centre) as its
        future."""
        scene = self.scene
        history, horizon = self.settings.windows.history_steps, self.settings.windows.future_steps
        past = slice(t - history + 1, t + 1)
        agents = self.xy.shape[0]
        x, y, heading, vx, vy = (np.zeros((agents, history + horizon)) for _ in range(5))
        valid = np.zeros((agents, history + horizon), bool)
        x[:, :history], y[:, :history] = self.xy[:, past, 0], self.xy[:, past, 1]
        heading[:, :history] = self.heading[:, past]
        vx[:, :history] = self.speed[:, past] * np.cos(self.heading[:, past])
        vy[:, :history] = self.speed[:, past] * np.sin(self.heading[:, past])
        seen = self.valid[:, past] & ~scene.hidden[:agents, past]
        distance = np.linalg.norm(self.xy[:, past] - self.xy[:1, past], axis=-1)
        valid[:, :history] = seen & (distance <= scene.cfg.view_radius_m)
        valid[0, :history] = True
        s_now, v_now = float(scene.state.s[0, 0]), max(float(scene.state.v[0, 0]), 1.0)
        ahead = s_now + v_now * STEP_S * np.arange(1, horizon + 1)
        route = np.full(horizon, scene.av_route_now())
        mission, mission_heading = scene.table.pose(route, ahead, np.zeros(horizon))
        x[0, history:], y[0, history:] = mission[:, 0], mission[:, 1]
        heading[0, history:] = mission_heading
        vx[0, history:] = v_now * np.cos(mission_heading)
        vy[0, history:] = v_now * np.sin(mission_heading)
        valid[0, history:] = True
        pedestrians = [ObjectType.PEDESTRIAN] * (agents - self.vehicles)
        return Recording(
            scenario_id=f"closed-loop-{t}",
            layout=self.layout,
            road=scene.road,
            x=x,
            y=y,
            heading=wrap_angle(heading),
            vx=vx,
            vy=vy,
            valid=valid,
            size=self.size,
            types=np.array([*scene.kinds, *pedestrians], np.int8),
            signal_lanes=scene.table.lane_ids[scene.table.signal_lane],
            signal_states=scene.signal_per_lane[t - history + 1 : t + 1 + horizon],
            tracks_to_predict=[],
            current_index=history - 1,
            decisions=[],
        )


def run_synthetic(
    driver: Any,
    *,
    layout: str,
    index: int,
    seed: int,
    settings: WindowSettings,
    world: WorldConfig | None = None,
    loop: LoopConfig | None = None,
    start_step: int | None = None,
) -> SyntheticWorld:
    """Scenario ``index`` of the world ``seed`` (as ``womd-prep synth`` draws it), driven by
    ``driver`` from ``start_step`` (None: the first with a whole history, ``T_h - 1`` of
    ``settings``) for ``loop.duration_s``; the world is made for ``settings``' windows
    (those of the cache its drivers learned from), which they build theirs with."""
    cfg, loop = (world or WorldConfig()).made_for(settings.windows), loop or LoopConfig()
    history = settings.windows.history_steps
    start = history - 1 if start_step is None else start_step
    if start < history - 1:
        raise ValueError(
            f"start_step must be at least {history - 1} (the cache's {history} steps of history)"
        )
    if start + loop.steps > cfg.num_steps:
        raise ValueError(
            f"start_step {start} + {loop.duration_s} s passes the world's {cfg.duration_s} s "
            "(duration_s=...)"
        )
    scene = Scene(np.random.default_rng([seed, index]), layout, cfg)
    planted = PlantedAV(cfg, np.random.default_rng(seed * 7919 + index))
    agents, steps = scene.state.s.shape[1] + len(scene.walkers.start), start + loop.steps + 1
    run = SyntheticWorld(
        scene, planted, layout, start, loop, settings,
        xy=np.zeros((agents, steps, 2)), heading=np.zeros((agents, steps)),
        speed=np.zeros((agents, steps)), valid=np.zeros((agents, steps), bool),
        route_offset=np.zeros(steps),
    )  # fmt: skip
    # the world's AV brings every driver to the same start
    drive_world(scene, planted, start + 1, on_step=run.record)
    drive(run, driver)
    return run


class PlantedDriver:
    """The world's own AV: planted cost, its rollouts, its choice noise (the reference)."""

    name = "planted driver"

    def decide(self, run: SyntheticWorld, t: int) -> Decision:
        scored = run.scored_now if run.scored_now is not None else run.planted.scored(run.scene, t)
        cfg = run.scene.cfg
        choice, _ = run.planted.draw(scored.features @ cfg.weight_vector, scored.valid)
        run.plan = Commitment(tuple(part[choice] for part in scored.script))
        return Decision(
            t,
            scored.proposals,
            planted_probabilities(cfg, scored.features, scored.valid),
            choice,
            scored.valid,
        )


def planted_probabilities(cfg: WorldConfig, features: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """The planted driver's choice distribution over proposals with these features."""
    cost = features @ cfg.weight_vector / max(cfg.temperature, 1e-6)
    p: np.ndarray = maxent_probabilities(cost[None], valid[None])[0]
    return p
