"""The synthetic world's settings (``conf/synth.yaml``, checked here) and the constants its
modules share."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from womd_tools.behaviour.features import planted_weights, weights_in_order
from womd_tools.behaviour.frenet import ProposalConfig
from womd_tools.behaviour.observation import ObservationConfig
from womd_tools.synth.traffic import Rules
from womd_tools.timing import STEP_S, steps

ROUTE_SPACING_M = 1.0  # the maps stage's maps.spacing_m
ROLLOUT_RADIUS_M = 120.0  # agents farther from the AV cannot reach it within the horizon


@dataclass(frozen=True)
class WorldConfig:
    duration_s: float = 20.0
    layouts: tuple[str, ...] = ("straight", "curved", "intersection", "merge")
    replan_s: float = 5.0  # the AV commits to a draw this long (5 s: label = decision)
    safety_check_s: float = 1.0  # and checks it this often, redrawing if it would collide
    first_decision_step: int = 19  # the windows' first current step (history steps - 1)
    weights: dict[str, float] = field(default_factory=planted_weights)
    temperature: float = 0.5  # the choice noise: 0 picks the cheapest proposal
    vehicle_spacing_m: float = 35.0  # mean distance between vehicles placed along a lane
    spawn_rate_per_s: float = 0.12  # arrivals per entry lane
    pedestrian_rate_per_s: float = 0.08  # per crosswalk
    cyclists: int = 1
    view_radius_m: float = 90.0
    occlusion_share: float = 0.15  # agents that drop out of view once for 0.3-1.5 s
    proposals: ProposalConfig = field(default_factory=ProposalConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    rules: Rules = field(default_factory=Rules)
    counterfactuals: int = 5  # proposals besides the chosen one whose rollouts are stored

    def __post_init__(self) -> None:
        weights_in_order(self.weights, "synth weights")
        if self.duration_s <= 1.0:
            raise ValueError("synth duration_s must be above 1 s")
        if not STEP_S <= self.replan_s <= self.proposals.horizon_s or self.first_decision_step < 0:
            raise ValueError(
                f"synth replan_s must lie in [{STEP_S}, {self.proposals.horizon_s}] s (the "
                f"proposal horizon), first_decision_step at least 0; got {self.replan_s}, "
                f"{self.first_decision_step}"
            )
        if self.counterfactuals < 0:
            raise ValueError("synth counterfactuals must be at least 0")
        if self.safety_check_s < STEP_S:
            raise ValueError(f"synth safety_check_s must be at least {STEP_S} s")
        if min(self.view_radius_m, self.observation.max_distance_m) > ROLLOUT_RADIUS_M:
            raise ValueError(
                f"synth: the AV observes agents up to {ROLLOUT_RADIUS_M} m away (the rollout "
                "radius); lower view_radius_m or observation.max_distance_m"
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
