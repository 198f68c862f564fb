"""The synthetic world's settings (``conf/synth.yaml``, checked here) and the constants its
modules share."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from womd_tools.behaviour.features import planted_weights, weights_in_order
from womd_tools.behaviour.frenet import ProposalConfig
from womd_tools.behaviour.observation import ObservationConfig
from womd_tools.configs import check_ranges, within
from womd_tools.errors import ConfigError
from womd_tools.timing import STEP_S, steps
from womd_tools.windows.extract import WindowConfig

ROUTE_SPACING_M = 1.0  # the maps stage's maps.spacing_m
ROLLOUT_RADIUS_M = 120.0  # agents farther from the AV cannot reach it within the horizon
# WorldConfig's settings the windows decide (WorldConfig.made_for), by what they follow.
MADE_FOR = {
    "first_decision_step": "windows.history_steps (minus 1)",
    "safety_check_s": "windows.stride",
    "observation": "windows.num_agents and windows.max_distance_m",
    "observation.num_agents": "windows.num_agents",
    "observation.max_distance_m": "windows.max_distance_m",
    "proposals.horizon_s": "windows.future_steps",
}


def refuse_made_for(name: str, where: str) -> None:
    """Refuses, in one line, a world setting that the windows decide."""
    if name in MADE_FOR:
        raise ConfigError(f"{where}{name} follows {MADE_FOR[name]}; set that instead")


@dataclass(frozen=True, slots=True)
class Rules:
    # a yielding vehicle waits while priority traffic is this much closer
    gap_s: float = within(0, 30, default=3.0)
    # stops for amber when it can at this deceleration
    amber_decel: float = within(0, 15, default=3.0, low_open=True)
    crosswalk_radius_m: float = within(0, 50, default=3.5)
    # drivers see a pedestrian coming this early
    crosswalk_anticipation_s: float = within(0, 30, default=4.0)
    # the hardest braking a driver accepts to yield to one
    yield_decel: float = within(0, 15, default=4.0, low_open=True)
    # a pedestrian waits while a vehicle is due this soon
    pedestrian_gap_s: float = within(0, 30, default=3.0)
    # then goes when every vehicle coming can stop
    pedestrian_max_wait_s: float = within(0, 300, default=6.0)
    politeness: float = within(0, 10, default=0.3)
    change_threshold: float = within(0, 10, default=0.4)  # m/s^2 a lane change must bring
    safe_decel: float = within(0, 15, default=3.0, low_open=True)
    # a vehicle cutting in is followed this early (0: once in)
    cut_in_anticipation_s: float = within(0, 30, default=1.5)
    # Drivers differ: each one's gap_s, politeness and cut_in_anticipation_s lie uniformly
    # within +-driver_spread of the values above (as a share), and a share of the vehicles
    # do not let anybody in: politeness and anticipation 0, shorter headways, a little
    # faster, and they close the gap on a vehicle moving into their lane ahead. 0 and 0:
    # everybody drives by the values above (the four layouts' default).
    driver_spread: float = within(0, 1, default=0.0)
    closing_share: float = within(0, 1, default=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class WorldConfig:
    # WOMD's scenes are 9.1 s and 20 s; a minute leaves room for longer closed-loop runs
    duration_s: float = within(1, 60, default=20.0, low_open=True)
    layouts: tuple[str, ...] = ("straight", "curved", "intersection", "merge")
    # the AV commits to a draw this long (5 s: label = decision), at most the proposal horizon
    replan_s: float = within(STEP_S, 20, default=5.0)
    # These four come from the windows the world is made for (made_for): it checks its
    # plan this often (their stride), redrawing if it would collide, ...
    safety_check_s: float = within(STEP_S, 20, default=1.0)
    # ... first decides at their first current step (history steps - 1), ...
    first_decision_step: int = within(0, 199, default=19)
    weights: dict[str, float] = field(default_factory=planted_weights)
    # the choice noise: 0 picks the cheapest proposal
    temperature: float = within(0, 100, default=0.5)
    # mean distance between vehicles placed along a lane: at least a car and its gap, so that
    # placing them along a lane ends
    vehicle_spacing_m: float = within(5, 1000, default=35.0)
    spawn_rate_per_s: float = within(0, 2, default=0.12)  # arrivals per entry lane
    pedestrian_rate_per_s: float = within(0, 2, default=0.08)  # per crosswalk
    cyclists: int = within(0, 16, default=1)
    view_radius_m: float = within(0, 1000, default=90.0, low_open=True)
    # agents that drop out of view once for 0.3-1.5 s
    occlusion_share: float = within(0, 1, default=0.15)
    # this share of the scenes put a slow heavy vehicle 20-40 m ahead of the AV in its lane:
    # staying behind it costs travel time, and getting past it means changing lanes
    slow_leader_share: float = within(0, 1, default=0.0)
    proposals: ProposalConfig = field(default_factory=ProposalConfig)  # ... over their future
    observation: ObservationConfig = field(default_factory=ObservationConfig)  # ... their slots
    rules: Rules = field(default_factory=Rules)
    # proposals besides the chosen one whose rollouts are stored
    counterfactuals: int = within(0, 99, default=5)

    def __post_init__(self) -> None:
        check_ranges(self)
        weights_in_order(self.weights, "synth weights")
        if self.proposals.dt != STEP_S:  # the rollouts advance the world's own steps
            raise ValueError(f"synth proposals.dt must be the world's step, {STEP_S} s")
        if self.replan_s > self.proposals.horizon_s:
            raise ValueError(
                f"synth replan_s must be at most the proposal horizon (windows.future_steps, "
                f"{self.proposals.horizon_s:g} s), got {self.replan_s}"
            )
        if self.first_decision_step > self.proposals.num_steps:
            # the AV's draw at step 0 (to start moving) lasts one horizon
            raise ValueError(
                f"synth: the first decision (windows.history_steps - 1, step "
                f"{self.first_decision_step}) must come within the horizon of the draw at step "
                f"0 (windows.future_steps, {self.proposals.num_steps} steps)"
            )
        if self.counterfactuals >= self.proposals.num_proposals:
            raise ValueError(
                f"synth counterfactuals must be below the {self.proposals.num_proposals} "
                f"proposals (proposals.num_speeds x 3), got {self.counterfactuals}"
            )
        if min(self.view_radius_m, self.observation.max_distance_m) > ROLLOUT_RADIUS_M:
            raise ValueError(
                f"synth: the AV observes agents up to {ROLLOUT_RADIUS_M} m away (the rollout "
                "radius); lower traffic.view_radius_m or windows.max_distance_m"
            )

    def made_for(self, windows: WindowConfig) -> WorldConfig:
        """This world made for ``windows`` (the window contract, ``conf/windows/``): its AV
        first decides at their first current step, checks its plan a stride apart, observes
        their slots and plans over their future, so a window of it holds what the AV
        decided from. :func:`womd_tools.synth.files.window_contract` reads it back."""
        return replace(
            self,
            first_decision_step=windows.history_steps - 1,
            safety_check_s=round(windows.stride * STEP_S, 9),
            observation=ObservationConfig(windows.num_agents, windows.max_distance_m),
            proposals=replace(self.proposals, horizon_s=round(windows.future_steps * STEP_S, 9)),
        )

    @property
    def num_steps(self) -> int:
        """WOMD's shapes: 9.1 s gives 91 steps, 20 s gives 199 (``training_20s``)."""
        count = steps(self.duration_s)
        return count if self.duration_s < 10 else count - 1

    @property
    def current_index(self) -> int:
        return 10 if self.duration_s < 10 else 0

    @property
    def weight_vector(self) -> np.ndarray:
        return weights_in_order(self.weights, "synth weights")
