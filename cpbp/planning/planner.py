"""The planner: ``plan(window) -> proposals, probabilities, choice``.

Proposals from the Frenet generator along the AV reference route, the other agents'
futures under every proposal from a predictor (for CMP one batched pass, the scene encoded
once), the seven features, and P ∝ exp(-w.f) with learned weights; the choice is the most
probable proposal.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from cpbp.planning.pipeline import proposal_features, proposals
from cpbp.planning.predictors import Predicted, Predictor
from womd_tools.behaviour.features import maxent_probabilities
from womd_tools.behaviour.frenet import ProposalConfig, Proposals


@dataclass
class Plan:
    proposals: Proposals  # (1, M, T) of the window
    probabilities: np.ndarray  # (M,)
    choice: int
    features: np.ndarray  # (M, 7)
    predicted: Predicted  # the other agents under every proposal
    seconds: dict[str, float]  # time spent per step


class Planner:
    def __init__(
        self,
        weights: np.ndarray,
        predictor: Predictor,
        proposal_config: ProposalConfig | None = None,
    ) -> None:
        self.weights, self.predictor = weights, predictor
        self.proposal_config = proposal_config  # None: as long as the windows' future

    def plan(self, window: dict[str, torch.Tensor]) -> Plan:
        """``window``: one window of the cache (a batch of one)."""
        seconds = {}
        start = time.perf_counter()
        plans = proposals(window, self.proposal_config)
        seconds["proposals"] = time.perf_counter() - start
        start = time.perf_counter()
        predicted = self.predictor.predict(window, plans)
        seconds["predictions"] = time.perf_counter() - start
        start = time.perf_counter()
        feats = proposal_features(window, plans, predicted)[0]
        probabilities = maxent_probabilities(feats @ self.weights, plans.valid[0])
        seconds["features and cost"] = time.perf_counter() - start
        choice = int(np.argmax(probabilities))
        return Plan(plans, probabilities, choice, feats, predicted, seconds)
