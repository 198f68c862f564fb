"""Drivers that decide from the window the cache would hold: the planner and every ranker.

The same driver drives in the synthetic world (:mod:`cpbp.closed_loop.synthetic`) and in
log replay (:mod:`cpbp.closed_loop.logs`). Each world builds the window of its state now
with the settings of the cache the driver learned from
(:func:`womd_tools.cache.window.build_windows`), and offers its own prediction of the
other agents under any plan, the *oracle*: the world's rollouts under each proposal in
the synthetic world, the logged futures in log replay. A driver configured with
:class:`Oracle` as its predictor uses that one; ``Oracle(reacts=False)`` the oracle's
prediction under the proposal that carries on for every proposal (nobody reacts to a change
of plan: in log replay the logged futures already are).

- :class:`PlannerDriver` - the paper's planner: proposals, predictions, a linear cost,
  the most probable proposal (``cpbp.planning.planner``);
- :class:`RankerDriver` - any ranker (``conf/ranker/NAME.yaml``, fitted as a planning run
  fits it) choosing its highest scored proposal: IDM + MOBIL, max-margin, manual, max-ent,
  the NN classifier and regressor;
- :class:`AlwaysBrake` - a driver that freezes, for the metrics to flag.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from cpbp.planning.pipeline import proposals
from cpbp.planning.planner import Planner
from cpbp.planning.predictors import Batch, Predicted, Predictor
from cpbp.planning.rankers import Ranker
from cpbp.planning.scored import scored_batch
from womd_tools.behaviour.frenet import Lateral, ProposalConfig, Proposals
from womd_tools.cache.layout import AgentChannel


@dataclass
class Choice:
    proposals: Proposals  # (1, M, T) of the window, in its AV frame
    probabilities: np.ndarray  # (M,) the driver's choice distribution
    choice: int


class WindowDriver(Protocol):
    name: str

    def choose(self, batch: Batch, oracle: Predictor) -> Choice: ...


class Oracle:
    """A driver's predictor that stands for the world's own prediction (see the module)."""

    def __init__(self, reacts: bool = True) -> None:
        self.reacts = reacts
        self.name = "oracle" if reacts else "non-reactive oracle"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        raise RuntimeError("the oracle predicts inside a closed loop, which supplies it")


class NobodyReacts:
    """``oracle``'s prediction under each window's proposal that carries on, for every
    proposal: the world as if nobody reacted to the AV changing its plan."""

    def __init__(self, oracle: Predictor) -> None:
        self.oracle = oracle
        self.name = f"non-reactive {oracle.name}"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        history = batch["agent_history"].numpy()[:, 0, -1]  # the AV now
        speed = np.hypot(history[:, AgentChannel.VX], history[:, AgentChannel.VY])
        row = plans.carrying_on(speed)
        each = self.oracle.predict(batch, plans)
        windows = np.arange(len(row))

        def carried(a: np.ndarray) -> np.ndarray:
            return np.broadcast_to(a[windows, row][:, None], a.shape)

        return Predicted(
            xy=carried(each.xy),
            heading=carried(each.heading),
            valid=each.valid,
            probability=carried(each.probability),
        )


def _bound(predictor: Predictor, oracle: Predictor) -> Predictor:
    if not isinstance(predictor, Oracle):
        return predictor
    return oracle if predictor.reacts else NobodyReacts(oracle)


class PlannerDriver:
    """The planner with ``weights`` (a linear cost, P ∝ exp(-w.f)) and ``predictor``."""

    def __init__(
        self,
        weights: np.ndarray,
        predictor: Predictor,
        name: str | None = None,
        proposal_config: ProposalConfig | None = None,
    ) -> None:
        self.weights, self.predictor, self.proposal_config = weights, predictor, proposal_config
        self.name = name or f"{predictor.name} + cost"

    def choose(self, batch: Batch, oracle: Predictor) -> Choice:
        planner = Planner(self.weights, _bound(self.predictor, oracle), self.proposal_config)
        plan = planner.plan(batch)
        return Choice(plan.proposals, plan.probabilities, plan.choice)


class RankerDriver:
    """A fitted ranker's highest scored proposal; its choice distribution is the softmax of
    its scores (for the costs that is P ∝ exp(-w.f), for IDM + MOBIL only an ordering)."""

    def __init__(
        self,
        ranker: Ranker,
        predictor: Predictor,
        name: str | None = None,
        proposal_config: ProposalConfig | None = None,
    ) -> None:
        self.ranker, self.predictor, self.proposal_config = ranker, predictor, proposal_config
        self.name = name or f"{ranker.name} + {predictor.name}"

    def choose(self, batch: Batch, oracle: Predictor) -> Choice:
        plans = proposals(batch, self.proposal_config)
        predicted = _bound(self.predictor, oracle).predict(batch, plans)
        scored = scored_batch(batch, plans, predicted, np.zeros(1, int), np.array(["loop"]))
        scores = self.ranker.scores(scored)[0]
        shown = np.where(np.isfinite(scores), scores, -np.inf)
        p = np.exp(shown - shown.max())
        return Choice(plans, p / p.sum(), int(np.argmax(shown)))


class AlwaysBrake:
    """Keeps its lane and brakes to a stop whatever happens: the keep-lane proposal of
    the lowest target speed (a driver that freezes, which the metrics must flag)."""

    name = "always brake"

    def choose(self, batch: Batch, oracle: Predictor) -> Choice:
        plans = proposals(batch)
        keep = np.flatnonzero(plans.lateral == Lateral.KEEP)
        choice = int(keep[np.argmin(plans.target_speed[0, keep])])
        p = np.zeros(len(plans.lateral))
        p[choice] = 1.0
        return Choice(plans, p, choice)
