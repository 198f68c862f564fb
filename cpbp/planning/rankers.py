"""Rankers: what orders the proposals of a decision. Each is chosen by a
``conf/ranker/NAME.yaml`` whose ``_target_`` names its class; a new one is one class with
``name``, ``uses_predictions``, ``fit(train)`` and ``scores(data) -> (W, M)`` (higher is
preferred, ``-inf`` for proposals that do not exist) and one YAML file.

Costs (linear in the paper's seven features, P ∝ exp(-w.f)): :class:`MaxEntCost` (the
paper's IRL), :class:`MaxMarginCost`, :class:`ManualCost` (weights set by hand),
:class:`PlantedCost` (the synthetic world's own). Baselines
(``cpbp/planning/baselines.py``): :class:`IdmMobil`, :class:`NNClassifier`,
:class:`NNRegressor`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from cpbp.planning.baselines import (
    classifier_scores,
    idm_mobil_scores,
    regressor_scores,
    train_classifier,
    train_regressor,
)
from cpbp.planning.irl import fit_weights
from cpbp.planning.scored import ScoredWindows
from womd_tools.behaviour.features import (
    feature_names,
    manual_weights,
    planted_weights,
    weights_in_order,
)
from womd_tools.errors import InputError


class Ranker(Protocol):
    name: str
    uses_predictions: bool  # False: the same ranking whatever the prediction model

    def fit(self, train: ScoredWindows) -> None: ...

    def scores(self, data: ScoredWindows) -> np.ndarray: ...


WEIGHTS_FILE = "weights.json"  # what train.py model=irl writes beside its metrics
# every ranker the reports compare, by its conf/ranker option
RANKERS = ("maxent", "maxmargin", "manual", "idm_mobil", "nn_classifier", "nn_regressor")


def load_weights(path: str | Path) -> np.ndarray:
    """A ``weights.json`` of ``train.py model=irl`` (feature name -> weight) as a vector in
    the cost features' order."""
    try:
        named = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: cannot read the cost weights: {err}") from err
    if not isinstance(named, dict) or set(named) != set(feature_names()):
        raise InputError(f"{path}: expected one weight for each of {list(feature_names())}")
    return weights_in_order(named, str(path))


class LinearCost:
    """A linear cost w.f over the features; ranks by -cost."""

    name = "linear"
    uses_predictions = True

    def __init__(self) -> None:
        self.weights = np.ones(len(feature_names()))

    def fit(self, train: ScoredWindows) -> None:
        """A fixed cost learns nothing."""

    def scores(self, data: ScoredWindows) -> np.ndarray:
        scores: np.ndarray = np.where(data.valid, -(data.features @ self.weights), -np.inf)
        return scores

    def named_weights(self) -> dict[str, float]:
        return dict(zip(feature_names(), self.weights.tolist(), strict=True))


class MaxEntCost(LinearCost):
    """Maximum-entropy IRL (``cpbp/planning/irl.py``), the paper's optimiser settings."""

    name = "maxent"
    objective = "maxent"

    def __init__(
        self,
        steps: int = 500,
        batch_size: int = 64,
        lr: float = 1e-2,
        weight_decay: float = 1e-2,
        decay_every: int = 50,
        seed: int = 0,
    ) -> None:
        super().__init__()
        self.steps, self.batch_size, self.lr = steps, batch_size, lr
        self.weight_decay, self.decay_every, self.seed = weight_decay, decay_every, seed

    def margin(self, train: ScoredWindows) -> np.ndarray | None:
        """Per proposal, what the objective owes beyond the label (max-margin only)."""
        return None

    def fit(self, train: ScoredWindows) -> None:
        self.fit_arrays(train.features, train.valid, train.label, self.margin(train))

    def fit_arrays(
        self,
        features: np.ndarray,
        valid: np.ndarray,
        label: np.ndarray,
        margin: np.ndarray | None = None,
    ) -> np.ndarray:
        """Fits on bare ``(W, M, F)`` features, ``(W, M)`` validity and ``(W,)`` labels;
        returns (and keeps) the weights."""
        self.weights = fit_weights(
            features,
            valid,
            label,
            steps=self.steps,
            batch_size=self.batch_size,
            lr=self.lr,
            weight_decay=self.weight_decay,
            decay_every=self.decay_every,
            objective=self.objective,
            seed=self.seed,
            margin=margin,
        )
        return self.weights


class MaxMarginCost(MaxEntCost):
    """Structured max-margin IRL: the label cheaper than every other proposal by a margin
    of its end-point distance to the human end point over ``margin_scale_m``."""

    name = "maxmargin"
    objective = "maxmargin"

    def __init__(self, *args: Any, margin_scale_m: float = 5.0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.margin_scale_m = margin_scale_m

    def margin(self, train: ScoredWindows) -> np.ndarray:
        distance = np.linalg.norm(train.ends - train.human_end[:, None], axis=-1)
        margin: np.ndarray = np.where(train.valid, distance / self.margin_scale_m, 0.0)
        return margin


class ManualCost(LinearCost):
    """Weights set by hand: each feature's ``manual_weight`` in the registry
    (:mod:`womd_tools.behaviour.features`, with the reasoning), ``weights`` overriding some."""

    name = "manual"
    defaults = staticmethod(manual_weights)

    def __init__(self, weights: Mapping[str, float] | None = None) -> None:
        super().__init__()
        given = dict(weights or {})
        if unknown := sorted(set(given) - set(feature_names())):
            raise ValueError(
                f"{self.name} weights: unknown {unknown}; known: {list(feature_names())}"
            )
        self.weights = weights_in_order(self.defaults() | given, f"{self.name} weights")


class PlantedCost(ManualCost):
    """The synthetic world's planted cost (each feature's ``planted_weight``; a world made
    with other ``weights`` passes them): on that world's proposals, the ceiling a learned
    cost can reach, its draws being noisy."""

    name = "planted"
    defaults = staticmethod(planted_weights)


class IdmMobil:
    """IDM for the speed and MOBIL for the lane, from the current states only."""

    name = "IDM + MOBIL"
    uses_predictions = False

    def __init__(self, threshold: float = 1.0, safe_decel: float = 3.0) -> None:
        self.threshold, self.safe_decel = threshold, safe_decel

    def fit(self, train: ScoredWindows) -> None:
        """A model-based rule learns nothing."""

    def scores(self, data: ScoredWindows) -> np.ndarray:
        return idm_mobil_scores(data, self.threshold, self.safe_decel)


class _LearnedRanker:
    """An MLP fitted on the IRL windows (``cpbp/planning/baselines.py``)."""

    uses_predictions = True

    def __init__(self, steps: int = 500, seed: int = 0) -> None:
        self.steps, self.seed = steps, seed
        self.net: torch.nn.Module | None = None

    def _train(self, train: ScoredWindows) -> torch.nn.Module:
        raise NotImplementedError

    def _scores(self, net: torch.nn.Module, data: ScoredWindows) -> np.ndarray:
        raise NotImplementedError

    def fit(self, train: ScoredWindows) -> None:
        self.net = self._train(train)

    def scores(self, data: ScoredWindows) -> np.ndarray:
        if self.net is None:
            raise RuntimeError(f"{type(self).__name__}: fit it first")
        return self._scores(self.net, data)


class NNClassifier(_LearnedRanker):
    """An MLP scores every proposal from its features, target speed, lane and end point."""

    name = "NN classifier"

    def _train(self, train: ScoredWindows) -> torch.nn.Module:
        return train_classifier(train, self.steps, self.seed)

    def _scores(self, net: torch.nn.Module, data: ScoredWindows) -> np.ndarray:
        return classifier_scores(net, data)


class NNRegressor(_LearnedRanker):
    """An MLP predicts the label's target speed and lane from the window."""

    name = "NN regressor"

    def _train(self, train: ScoredWindows) -> torch.nn.Module:
        return train_regressor(train, self.steps, self.seed)

    def _scores(self, net: torch.nn.Module, data: ScoredWindows) -> np.ndarray:
        return regressor_scores(net, data)
