"""Prediction models for planning: the other agents' futures under every proposal.

A predictor is any object with a ``name`` and ``predict(batch, plans) -> Predicted``; each
is chosen by a ``conf/prediction/NAME.yaml`` whose ``_target_`` names its class. A new one
is one class and one YAML file.

- :class:`CMPPredictor` - a trained CMP network; the scene is encoded once per window and
  broadcast over the proposals. ``conditional`` states what the checkpoint must be (plan-
  conditioned or ``fusion=none``) and is checked when it loads.
- :class:`CTRVPredictor` - constant turn rate and velocity from the last two history steps.
- :class:`LoggedFuturePredictor` - the logged futures, the same under every proposal
  ("oracle"). In a reactive world they are the reaction to the plan the AV took, not a
  non-reactive prediction (``womd_tools/synth/headroom.py``).
- :class:`WorldRolloutPredictor` - a synthetic world's own rollouts under each proposal
  ("world"): the reactive truth, the ceiling of any conditional prediction. It needs to know
  which windows it predicts, so it offers ``predict_rows`` (:class:`RowPredictor`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np
import torch

from cpbp.models.checkpoint import CheckpointError, load_network
from cpbp.models.cmp import CMP
from womd_tools.behaviour.frenet import Proposals
from womd_tools.cache.layout import AgentChannel
from womd_tools.errors import InputError
from womd_tools.geometry import wrap_angle
from womd_tools.timing import STEP_S

if TYPE_CHECKING:
    from cpbp.data.cache import CacheSplit
    from cpbp.data.counterfactual import Counterfactuals

Batch = dict[str, torch.Tensor]


@dataclass
class Predicted:
    """The other agents (slots 1..N) under each proposal: ``xy`` ``(B, M, K, N, T, 2)`` in
    the AV frame, ``heading`` ``(B, M, K, N, T)``, ``valid`` ``(B, N, T)`` and mode
    probabilities ``(B, M, K)``."""

    xy: np.ndarray
    heading: np.ndarray
    valid: np.ndarray
    probability: np.ndarray


class Predictor(Protocol):
    name: str

    def predict(self, batch: Batch, plans: Proposals) -> Predicted: ...


@runtime_checkable
class RowPredictor(Protocol):
    """A predictor that must know which windows of which split ``batch`` holds (the scoring
    loop asks it with ``predict_rows``)."""

    name: str

    def predict_rows(
        self, split: CacheSplit, rows: np.ndarray, batch: Batch, plans: Proposals
    ) -> Predicted: ...


def _np(batch: Batch, name: str) -> np.ndarray:
    value = batch[name]
    return value.numpy().astype(np.float64) if value.is_floating_point() else value.numpy()


def alive_now(batch: Batch) -> np.ndarray:
    """``(B, S)`` whether each slot holds an agent that is valid at the current step."""
    alive: np.ndarray = (
        batch["agent_valid"].numpy() & batch["agent_history_valid"].numpy()[:, :, -1]
    )
    return alive


def _others_now(batch: Batch) -> tuple[np.ndarray, np.ndarray]:
    """The other agents' history ``(B, N, T_h, 5)``, and whether each is valid now, ``(B, N)``."""
    return _np(batch, "agent_history")[:, 1:], alive_now(batch)[:, 1:]


def _shared(xy: np.ndarray, heading: np.ndarray, valid: np.ndarray, plans: Proposals) -> Predicted:
    """One future ``(B, N, T, ...)`` for every proposal (a non-conditional model)."""
    b, m = plans.xy.shape[:2]
    return Predicted(
        xy=np.broadcast_to(xy[:, None, None], (b, m, 1, *xy.shape[1:])),
        heading=np.broadcast_to(heading[:, None, None], (b, m, 1, *heading.shape[1:])),
        valid=valid,
        probability=np.ones((b, m, 1)),
    )


class LoggedFuturePredictor:
    """The logged futures of the other agents (what they did under the plan the AV took)."""

    name = "oracle"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        _, alive = _others_now(batch)
        future = _np(batch, "agent_future")[:, 1:]
        valid = alive[:, :, None] & batch["agent_future_valid"].numpy()[:, 1:]
        return _shared(
            future[..., [AgentChannel.X, AgentChannel.Y]],
            future[..., AgentChannel.HEADING],
            valid,
            plans,
        )


class CTRVPredictor:
    """Constant turn rate and velocity from the last two history steps."""

    name = "ctrv"

    def __init__(self, time_step_s: float = STEP_S) -> None:
        self.dt = time_step_s

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        history, alive = _others_now(batch)
        c = AgentChannel
        now, before = history[:, :, -1], history[:, :, -2]
        t = plans.xy.shape[2]
        speed = np.hypot(now[..., c.VX], now[..., c.VY])
        turn = wrap_angle(now[..., c.HEADING] - before[..., c.HEADING]) / self.dt
        heading = now[..., c.HEADING, None] + turn[..., None] * np.arange(1, t + 1) * self.dt
        step = np.stack([np.cos(heading), np.sin(heading)], -1) * (speed[..., None, None] * self.dt)
        xy = now[..., None, [c.X, c.Y]] + np.cumsum(step, axis=-2)
        return _shared(xy, heading, np.repeat(alive[:, :, None], t, axis=2), plans)


def _headings(xy: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Headings along trajectories ``(..., T, 2)`` from their steps (``start`` at rest)."""
    step = np.diff(xy, axis=-2, prepend=xy[..., :1, :])
    heading = np.arctan2(step[..., 1], step[..., 0])
    moving = np.hypot(step[..., 0], step[..., 1]) > 0.05
    return np.where(moving, heading, start[..., None])


class CMPPredictor:
    """A trained CMP network's joint futures under each proposal (means of its Gaussians)."""

    def __init__(
        self,
        checkpoint: str | Path | None = None,
        conditional: bool = True,
        network: CMP | None = None,
    ) -> None:
        if network is None:
            if checkpoint is None:
                raise CheckpointError(
                    "a CMP predictor needs a checkpoint (prediction.checkpoint=…)"
                )
            network = load_network(checkpoint)
        uses_plan = bool(network.fusion.uses_plan)
        if uses_plan != conditional:
            want = "a plan-conditioned fusion" if conditional else "fusion=none"
            raise CheckpointError(
                f"{checkpoint or 'network'}: trained with fusion={network.fusion.name}, "
                f"this predictor needs {want}"
            )
        self.network = network.eval()
        self.name = "cmp" if conditional else "noncond"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        history, alive = _others_now(batch)
        t = plans.xy.shape[2]
        current = history[:, :, -1, [AgentChannel.X, AgentChannel.Y]]
        heading0 = history[:, :, -1, AgentChannel.HEADING]
        plan = torch.as_tensor(plans.plan, dtype=torch.float32)
        means, probs = [], []
        with torch.no_grad():
            for k in range(plan.shape[0]):  # one window at a time: its scene encoded once
                window = {name: value[k : k + 1] for name, value in batch.items()}
                out = self.network.predict_plans(window, plan[k])
                means.append(out.mean.numpy())
                probs.append(torch.softmax(out.logits, -1).numpy())
        xy = current[:, None, None, :, None, :] + np.stack(means)  # (B, M, K, N, T, 2)
        return Predicted(
            xy=xy,
            heading=_headings(xy, heading0[:, None, None]),
            valid=np.repeat(alive[:, :, None], t, axis=2),
            probability=np.stack(probs),
        )


# proposals besides the chosen one a world must store for prediction=world: all of them
ALL_PROPOSALS = 29


def missing_world_rollouts(counterfactuals: Path | None) -> str | None:
    """Why the world of ``counterfactuals`` (its ``counterfactuals.parquet``) cannot give
    its rollouts under every proposal; None when it can."""
    if counterfactuals is None or not counterfactuals.is_file():
        return f"no counterfactuals.parquet at {counterfactuals}: not a synthetic world"
    world = counterfactuals.parent / "world.json"
    try:
        stored = int(json.loads(world.read_text())["settings"]["world"]["counterfactuals"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"{world}: cannot read its counterfactuals setting ({err})"
    if stored < ALL_PROPOSALS:
        return (
            f"{world}: rollouts under {stored} proposals besides the chosen one; "
            f"prediction=world needs counterfactuals={ALL_PROPOSALS} (every valid proposal)"
        )
    return None


class WorldRolloutPredictor:
    """A synthetic world's rollouts of the other agents under each proposal, as it stored
    them at every decision window (``counterfactuals.parquet``): the reactive truth. The
    world must store one under every proposal its AV could take (``counterfactuals=29``). A
    proposal the planner offers and the world's AV did not (a lane change the maps stage
    offers where the world's lane has no neighbour) gets the logged futures; ``not_offered``
    counts them, of ``offered``."""

    name = "world"

    def __init__(self, counterfactuals: str | Path, prep_root: str | Path) -> None:
        self.path, self.root = Path(counterfactuals), Path(prep_root)
        self._loaded: dict[str, tuple[Counterfactuals, dict[int, int]]] = {}
        self.offered = self.not_offered = 0

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        raise TypeError("the world's rollouts are per window: use predict_rows")

    def _of(self, split: CacheSplit) -> tuple[Counterfactuals, dict[int, int]]:
        if split.split not in self._loaded:
            from cpbp.data import counterfactual

            if reason := missing_world_rollouts(self.path):
                raise InputError(reason)
            cf = counterfactual.load(self.path, self.root, split.store)
            self._loaded[split.split] = cf, {int(r): w for w, r in enumerate(cf.rows.tolist())}
        return self._loaded[split.split]

    def predict_rows(
        self, split: CacheSplit, rows: np.ndarray, batch: Batch, plans: Proposals
    ) -> Predicted:
        cf, where = self._of(split)
        history, alive = _others_now(batch)
        b, m, t = plans.speed.shape
        n = alive.shape[1]
        xy = np.zeros((b, m, 1, n, t, 2))
        valid = np.zeros((b, n, t), bool)
        for i, row in enumerate(np.asarray(rows).tolist()):
            w = where.get(int(row))
            if w is None:
                raise InputError(
                    f"{self.path}: no rollouts stored for window {row} of the {split.split} "
                    "split (prediction=world scores the world's decision windows)"
                )
            stored = {int(p): k for k, p in enumerate(cf.proposal[w].tolist()) if p >= 0}
            chosen = int(np.argmax(cf.chosen[w]))
            offered = np.flatnonzero(plans.valid[i]).tolist()
            self.offered += len(offered)
            for j in offered:
                self.not_offered += j not in stored
                xy[i, j, 0] = cf.future[w, stored.get(j, chosen), 1:]
            valid[i] = alive[i, :, None] & cf.future_valid[w, chosen, 1:]
        heading0 = history[:, :, -1, AgentChannel.HEADING]
        return Predicted(
            xy=xy,
            heading=_headings(xy, heading0[:, None, None]),
            valid=valid,
            probability=np.ones((b, m, 1)),
        )
