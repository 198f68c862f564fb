"""The Lightning module that trains the CMP network.

During training the plan is the AV's logged future (``plan_target``), as in the paper, or on a
synthetic world also a stored counterfactual plan, in pairs (``data.counterfactual_training``;
``paired_weight`` weighs the paired-difference term of :func:`cpbp.models.objectives.loss`).
The plan path (plan encoder, influence, reaction head) learns at ``plan_lr_scale`` times
``lr``: its output layer starts at zero, and Adam grows a weight by about ``lr`` a step,
so at the scene's rate the plan's effect took hundreds of steps to reach metres
(measured: fitting 16 pairs' plan effect alone, the paired term fell 32 % in 60 steps at
1e-3 and 76 % at 1e-2).
Adam at ``lr`` halved every ``lr_step_epochs``; gradient clipping is the trainer's
(``gradient_clip_val``). Metrics: ``val/min_ade``, ``val/min_fde`` (joint, best mode) and
the loss terms; the same under ``test/``.
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import lightning as L
import torch
from torch import Tensor

from cpbp.models.cmp import CMP, CMPConfig
from cpbp.models.objectives import loss, min_ade_fde, most_likely_ade_fde, training_targets


class CMPModule(L.LightningModule):
    def __init__(
        self,
        model: CMPConfig | dict[str, Any],  # a checkpoint gives back the dict saved
        lr: float = 2e-4,
        lr_step_epochs: int = 5,
        lr_gamma: float = 0.5,
        paired_weight: float = 5.0,
        plan_lr_scale: float = 1.0,
        route_weight: float = 1.0,
        displacement_weight: float = 1.0,
    ) -> None:
        super().__init__()
        cfg = model if isinstance(model, CMPConfig) else CMPConfig(**model)
        model = asdict(cfg)  # what the checkpoint keeps (save_hyperparameters reads it)
        self.save_hyperparameters()
        self.net = CMP(cfg)

    def setup(self, stage: str) -> None:
        """Refuses a cache whose horizon or time step is not the network's, before any step."""
        data = getattr(self.trainer, "datamodule", None)
        layout = getattr(data, "layout", None)
        if layout is not None:
            layout.require(**self.net.cfg.cache_requirements())

    def forward(self, batch: dict[str, Tensor]) -> Any:
        return self.net(batch)

    def _step(self, batch: dict[str, Tensor], prefix: str) -> Tensor:
        prediction = self.net(batch, ranked=False)
        target = training_targets(self.net.cfg, batch)
        h = self.hparams
        total, parts = loss(
            prediction,
            target,
            batch,
            h["paired_weight"],
            h["route_weight"],
            h["displacement_weight"],
        )
        size = int(batch["agent_history"].shape[0])
        sync = prefix != "train"  # epoch metrics averaged over the ranks of a DDP run
        self.log(f"{prefix}/loss", total, batch_size=size, prog_bar=not sync, sync_dist=sync)
        for name, value in parts.items():
            self.log(f"{prefix}/{name}", value, batch_size=size, sync_dist=sync)
        if sync:
            ade, fde = min_ade_fde(prediction, target)
            self.log(
                f"{prefix}/min_ade", ade.nanmean(), batch_size=size, prog_bar=True, sync_dist=True
            )
            self.log(f"{prefix}/min_fde", fde.nanmean(), batch_size=size, sync_dist=True)
            ranked = prediction.ranked(batch["agent_valid"][:, 1:].bool())
            ade, fde = most_likely_ade_fde(ranked, target)
            self.log(f"{prefix}/ade", ade.nanmean(), batch_size=size, prog_bar=True, sync_dist=True)
            self.log(f"{prefix}/fde", fde.nanmean(), batch_size=size, sync_dist=True)
        return total

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        return self._step(batch, "train")

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._step(batch, "val")

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._step(batch, "test")

    def configure_optimizers(self) -> Any:
        lr = self.hparams["lr"]
        plan = self.net.plan_parameters()
        chosen = {id(p) for p in plan}
        scene = [p for p in self.parameters() if id(p) not in chosen]
        groups = [{"params": scene, "lr": lr}]
        if plan:
            groups.append({"params": plan, "lr": lr * self.hparams["plan_lr_scale"]})
        optimizer = torch.optim.Adam(groups, lr=lr)
        schedule = torch.optim.lr_scheduler.StepLR(
            optimizer, step_size=self.hparams["lr_step_epochs"], gamma=self.hparams["lr_gamma"]
        )
        return {
            "optimizer": optimizer,
            "lr_scheduler": {"scheduler": schedule, "interval": "epoch"},
        }
