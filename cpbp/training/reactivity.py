"""Accuracy and reactivity measured while training: does the network beat its baselines,
and does its prediction move with the plan?

A conditional network that ignores the plan trains to a fine minADE, so the loss alone
cannot tell it from a non-conditional one (DESIGN: "conditioning is measured, not assumed").
:class:`ReactivityMonitor` measures, every ``every_n_steps`` training steps and when
training ends, on the validation split:

- ``val/follower_response_ratio``: the AV's followers' predicted extra distance in 5 s under
  the fastest vs the slowest stored plan, over the true one (the world's counterfactuals,
  :func:`cpbp.models.reactivity.follower_response`); ``val/follower_response_m`` and
  ``val/follower_response_true_m`` beside it. Needs ``data.counterfactuals``.
- ``val/plan_effect_slope``: every interacting agent's predicted end-point change between
  those two plans against the world's, the slope (:func:`cpbp.models.reactivity.
  plan_effect`; 1: the world's reaction, 0: none).
- ``val/plan_shuffle_gap``: the loss with the plans shuffled across the batch minus the
  loss with each window's own plan (:func:`cpbp.models.reactivity.plan_shuffle_gap`).
- ``val/ade_most_likely`` beside ``val/ade_constant_velocity`` and ``val/ade_prior`` (the
  decaying acceleration along the own lane, the route decoder's zero output) on the same
  agents and steps, over ``max_batches`` validation batches.

Each measurement is logged to the trainer's loggers, kept in :attr:`ReactivityMonitor.
history` with the CPU minutes since training began (the learning curve, ``bench/
learning_curve.py``), and printed as one line, so a run that ignores the plan or loses to
its baselines shows after minutes, not after an evaluation.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from typing import Any

import lightning as L
import torch
from lightning.pytorch.utilities import rank_zero_info

from cpbp.models.baselines import along_own_lane, constant_velocity
from cpbp.models.cmp import CMP, Prediction
from cpbp.models.objectives import mode_errors, targets
from cpbp.models.reactivity import most_likely, plan_responses, plan_shuffle_gap


class ReactivityMonitor(L.Callback):
    def __init__(self, every_n_steps: int = 100, max_batches: int = 4) -> None:
        if every_n_steps < 1 or max_batches < 1:
            raise ValueError("every_n_steps and max_batches must be at least 1")
        self.every_n_steps, self.max_batches = every_n_steps, max_batches
        self.last: dict[str, float] = {}
        self.history: list[dict[str, float]] = []  # every measurement: the learning curve
        self._cpu_start = time.process_time()

    def measure(self, pl_module: L.LightningModule, data: Any) -> dict[str, float]:
        """The figures of ``pl_module.net`` on ``data``'s validation split."""
        network = pl_module.net
        assert isinstance(network, CMP)
        was_training = network.training
        network.eval()
        try:
            batches = list(itertools.islice(iter(data.val_dataloader()), self.max_batches))
            out = accuracy(network, batches)
            out["val/plan_shuffle_gap"] = (
                plan_shuffle_gap(network, batches) if network.fusion.uses_plan else 0.0
            )
            cf = getattr(data, "val_counterfactuals", None)
            if cf is not None and len(cf):
                source = data.val_set
                response, effect = plan_responses(
                    most_likely(network), lambda rows: source[rows.tolist()], cf
                )
                if len(response):
                    predicted, true = response.predicted_gap_m, response.true_gap_m
                    out["val/follower_response_m"] = predicted
                    out["val/follower_response_true_m"] = true
                    out["val/follower_response_ratio"] = predicted / true if true else float("nan")
                    out["val/followers"] = float(len(response))
                if len(effect):
                    out["val/plan_effect_slope"] = effect.slope
            return out
        finally:
            network.train(was_training)

    def _report(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        data = trainer.datamodule  # type: ignore[attr-defined]
        if data is None:
            return
        self.last = self.measure(pl_module, data)
        self.last["cpu_minutes"] = (time.process_time() - self._cpu_start) / 60
        self.history.append({"step": float(trainer.global_step), **self.last})
        for logger in trainer.loggers:
            logger.log_metrics(self.last, step=trainer.global_step)
        rank_zero_info(f"step {trainer.global_step}: {describe(self.last)}")

    def on_train_batch_end(
        self,
        trainer: L.Trainer,
        pl_module: L.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
    ) -> None:
        if trainer.global_step % self.every_n_steps == 0:
            self._report(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._report(trainer, pl_module)


@torch.no_grad()
def accuracy(network: CMP, batches: list[dict[str, Any]]) -> dict[str, float]:
    """The most likely mode's ADE over ``batches`` beside constant velocity's and the
    network's own physics prior's (decaying acceleration along the own lane) on the same
    agents and steps: the baselines it must beat; metres per agent and step."""
    cfg = network.cfg
    steps = cfg.future_steps
    guesses: dict[str, Callable[[dict[str, Any]], Prediction]] = {
        "val/ade_most_likely": network,
        "val/ade_constant_velocity": lambda b: constant_velocity(b, steps, cfg.time_step_s),
        "val/ade_prior": lambda b: along_own_lane(
            b, steps, cfg.time_step_s, cfg.route_spacing_m, accelerate=True
        ),
    }
    sums = dict.fromkeys(guesses, 0.0)
    count = 0
    for batch in batches:
        target = targets(batch)
        for name, guess in guesses.items():
            prediction = guess(batch)
            errors = mode_errors(prediction, target)  # (B, K, N, T), 0 where invalid
            top = prediction.logits.argmax(-1)
            sums[name] += float(errors[torch.arange(len(top)), top].sum())
        count += int(target.valid.sum())
    return {k: v / count for k, v in sums.items()} if count else {}


def describe(figures: dict[str, float]) -> str:
    """One line: the most likely mode's ADE beside constant velocity's, the followers'
    response and the plan-shuffle gap."""
    parts = []
    if "val/ade_most_likely" in figures:
        parts.append(
            f"ADE {figures['val/ade_most_likely']:.2f} m (constant velocity "
            f"{figures['val/ade_constant_velocity']:.2f} m, decaying acceleration along the "
            f"lane {figures['val/ade_prior']:.2f} m)"
        )
    if "val/follower_response_m" in figures:
        parts.append(
            f"followers' response {figures['val/follower_response_m']:.2f} m predicted / "
            f"{figures['val/follower_response_true_m']:.2f} m true "
            f"({figures['val/follower_response_ratio']:.0%}, "
            f"{figures['val/followers']:.0f} followers)"
        )
    if "val/plan_effect_slope" in figures:
        parts.append(f"plan-effect slope {figures['val/plan_effect_slope']:.2f}")
    if "val/plan_shuffle_gap" in figures:
        parts.append(f"plan-shuffle gap {figures['val/plan_shuffle_gap']:+.4f}")
    return "; ".join(parts) if parts else "no validation windows to measure reactivity on"
