"""The non-reactive oracle: every proposal gets the prediction under the one that carries on."""

from __future__ import annotations

import numpy as np

from cpbp.closed_loop.drivers import NobodyReacts, Oracle, _bound
from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.planning.pipeline import proposals
from cpbp.planning.predictors import Batch, Predicted
from womd_tools.behaviour.frenet import Lateral, Proposals
from womd_tools.cache.layout import AgentChannel


class _EachItsOwn:
    """A prediction that differs under every proposal: each agent shadows the plan."""

    name = "each its own"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        b, m, t = plans.speed.shape
        n = batch["agent_history"].shape[1] - 1
        xy = np.broadcast_to(plans.xy[:, :, None, None], (b, m, 1, n, t, 2)) + 1.0
        return Predicted(
            xy=xy,
            heading=np.broadcast_to(plans.heading[:, :, None, None], (b, m, 1, n, t)),
            valid=np.ones((b, n, t), bool),
            probability=np.ones((b, m, 1)),
        )


def test_every_proposal_gets_the_prediction_under_the_proposal_that_carries_on(synth_cache):
    split = CacheSplit(cache_dir(synth_cache), "train")
    batch = split.batch(np.arange(min(6, len(split))))
    plans = proposals(batch)
    oracle = _EachItsOwn()
    assert _bound(Oracle(), oracle) is oracle
    nobody = _bound(Oracle(reacts=False), oracle)
    assert isinstance(nobody, NobodyReacts)
    predicted = nobody.predict(batch, plans)
    now = batch["agent_history"].numpy()[:, 0, -1]
    speed = np.hypot(now[:, AgentChannel.VX], now[:, AgentChannel.VY])
    for b in range(plans.xy.shape[0]):
        keep = np.flatnonzero(plans.lateral == Lateral.KEEP)
        row = keep[np.argmin(np.abs(plans.target_speed[b, keep] - speed[b]))]
        want = plans.xy[b, row] + 1.0
        for m in range(plans.xy.shape[1]):
            np.testing.assert_allclose(predicted.xy[b, m, 0, 0], want)
    assert nobody.name == "non-reactive each its own"
