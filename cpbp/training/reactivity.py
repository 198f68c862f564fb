"""Reactivity measured while training: does the prediction move with the plan?

A conditional network that ignores the plan trains to a fine minADE, so the loss alone
cannot tell it from a non-conditional one (DESIGN: "conditioning is measured, not assumed").
:class:`ReactivityMonitor` measures, every ``every_n_steps`` training steps and when
training ends, on the validation split:

- ``val/follower_response_ratio``: the AV's followers' predicted extra distance in 5 s under
  the fastest vs the slowest stored plan, over the true one (the world's counterfactuals,
  :func:`cpbp.models.reactivity.follower_response`); ``val/follower_response_m`` and
  ``val/follower_response_true_m`` beside it. Needs ``data.counterfactuals``.
- ``val/plan_shuffle_gap``: the loss with the plans shuffled across the batch minus the
  loss with each window's own plan (:func:`cpbp.models.reactivity.plan_shuffle_gap`).

Each measurement is logged to the trainer's loggers and printed as one line, so a run that
ignores the plan shows after minutes, not after an evaluation.
"""

from __future__ import annotations

import itertools
from typing import Any

import lightning as L
from lightning.pytorch.utilities import rank_zero_info

from cpbp.models.cmp import CMP
from cpbp.models.reactivity import follower_response, most_likely, plan_shuffle_gap


class ReactivityMonitor(L.Callback):
    def __init__(self, every_n_steps: int = 100, max_batches: int = 4) -> None:
        if every_n_steps < 1 or max_batches < 1:
            raise ValueError("every_n_steps and max_batches must be at least 1")
        self.every_n_steps, self.max_batches = every_n_steps, max_batches
        self.last: dict[str, float] = {}

    def measure(self, pl_module: L.LightningModule, data: Any) -> dict[str, float]:
        """The figures of ``pl_module.net`` on ``data``'s validation split."""
        network = pl_module.net
        assert isinstance(network, CMP)
        was_training = network.training
        network.eval()
        try:
            out: dict[str, float] = {}
            if network.fusion.uses_plan:
                batches = itertools.islice(iter(data.val_dataloader()), self.max_batches)
                out["val/plan_shuffle_gap"] = plan_shuffle_gap(network, batches)
            else:
                out["val/plan_shuffle_gap"] = 0.0
            cf = getattr(data, "val_counterfactuals", None)
            if cf is not None and len(cf):
                source = data.val_set
                response = follower_response(
                    most_likely(network), lambda rows: source[rows.tolist()], cf
                )
                if len(response):
                    predicted, true = response.predicted_gap_m, response.true_gap_m
                    out["val/follower_response_m"] = predicted
                    out["val/follower_response_true_m"] = true
                    out["val/follower_response_ratio"] = predicted / true if true else float("nan")
                    out["val/followers"] = float(len(response))
            return out
        finally:
            network.train(was_training)

    def _report(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        data = trainer.datamodule  # type: ignore[attr-defined]
        if data is None:
            return
        self.last = self.measure(pl_module, data)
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


def describe(figures: dict[str, float]) -> str:
    """One line: the followers' response and the plan-shuffle gap."""
    parts = []
    if "val/follower_response_m" in figures:
        parts.append(
            f"followers' response {figures['val/follower_response_m']:.2f} m predicted / "
            f"{figures['val/follower_response_true_m']:.2f} m true "
            f"({figures['val/follower_response_ratio']:.0%}, "
            f"{figures['val/followers']:.0f} followers)"
        )
    if "val/plan_shuffle_gap" in figures:
        parts.append(f"plan-shuffle gap {figures['val/plan_shuffle_gap']:+.4f}")
    return "; ".join(parts) if parts else "no validation windows to measure reactivity on"
