"""Maximum-entropy IRL of a linear cost over proposal features, and the max-margin variant
the paper compares with.

Max-margin is structured and loss-augmented: the human (label) proposal must be cheaper than
every other proposal m by a margin that grows with how far m ends from the human end point,
``Δ_m = |end_m - end_human| / margin_scale_m``; the loss is the hinge
``max_m [w.f_label - w.f_m + Δ_m]_+`` with L2 regularisation (the optimiser's weight decay).
A fixed margin of 1 against 29 near-duplicates has the optimum w ≈ 0; a margin that is zero
for proposals as good as the label and large for far ones does not.

P(proposal m) = exp(-w . f_m) / sum over valid proposals; the loss is the negative log
likelihood of the human (label) proposal. Optimiser as the paper: Adam, lr 1e-2 decayed by
0.9 every 50 steps, weight decay 1e-2, batch 64, 500 steps. The features are computed once
(against whatever predictions a variant uses) and cached, so IRL iterations never rerun a
prediction network.
"""

from __future__ import annotations

from typing import Any

import lightning as L
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, TensorDataset

from cpbp.quiet import quiet_lightning
from womd_tools.behaviour.features import feature_names


class MaxEntIRL(L.LightningModule):
    def __init__(
        self,
        num_features: int | None = None,  # None: every registered cost feature
        lr: float = 1e-2,
        weight_decay: float = 1e-2,
        decay_every: int = 50,
        decay: float = 0.9,
        objective: str = "maxent",
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        count = len(feature_names()) if num_features is None else num_features
        self.weights = torch.nn.Parameter(torch.ones(count))

    def logits(self, features: Tensor, valid: Tensor) -> Tensor:
        """``(B, M)`` log-probabilities up to a constant; invalid proposals get -inf."""
        cost = features @ self.weights
        return (-cost).masked_fill(~valid, float("-inf"))

    def _nll(self, batch: list[Tensor]) -> tuple[Tensor, Tensor]:
        features, valid, label, margin = batch
        logits = self.logits(features, valid)
        if self.hparams["objective"] == "maxmargin":
            # Loss-augmented: the most violating proposal, its margin counted (the label's 0).
            chosen = logits.gather(1, label[:, None])[:, 0]
            augmented = (logits + margin).masked_fill(~valid, float("-inf"))
            nll = torch.relu(augmented.max(dim=1).values - chosen).mean()
        else:
            nll = torch.nn.functional.cross_entropy(logits, label)
        accuracy = (logits.argmax(-1) == label).float().mean()
        return nll, accuracy

    def training_step(self, batch: list[Tensor], batch_idx: int) -> Tensor:
        nll, accuracy = self._nll(batch)
        size = int(batch[0].shape[0])
        self.log("irl/nll", nll, batch_size=size, prog_bar=True)
        self.log("irl/accuracy", accuracy, batch_size=size)
        return nll

    def configure_optimizers(self) -> Any:
        h = self.hparams
        optimizer = torch.optim.Adam(self.parameters(), lr=h["lr"], weight_decay=h["weight_decay"])
        schedule = torch.optim.lr_scheduler.StepLR(optimizer, h["decay_every"], h["decay"])
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}


def feature_loader(
    features: np.ndarray,
    valid: np.ndarray,
    label: np.ndarray,
    batch_size: int = 64,
    seed: int = 0,
    margin: np.ndarray | None = None,
) -> DataLoader[tuple[Tensor, ...]]:
    """Shuffled batches of ``(features (M, F), valid (M,), label, margin (M,))`` per
    decision (``margin``: max-margin's Δ per proposal, zeros when not given)."""
    data = TensorDataset(
        torch.as_tensor(features, dtype=torch.float32),
        torch.as_tensor(valid, dtype=torch.bool),
        torch.as_tensor(label, dtype=torch.long),
        torch.as_tensor(np.zeros(valid.shape) if margin is None else margin, dtype=torch.float32),
    )
    generator = torch.Generator().manual_seed(seed)
    return DataLoader(data, batch_size=batch_size, shuffle=True, generator=generator)


def fit_weights(
    features: np.ndarray,
    valid: np.ndarray,
    label: np.ndarray,
    *,
    steps: int = 500,
    batch_size: int = 64,
    seed: int = 0,
    lr: float = 1e-2,
    weight_decay: float = 1e-2,
    decay_every: int = 50,
    objective: str = "maxent",
    margin: np.ndarray | None = None,
) -> np.ndarray:
    """Trains :class:`MaxEntIRL` (or its max-margin variant) for ``steps``; returns w."""
    L.seed_everything(seed, verbose=False)
    module = MaxEntIRL(
        features.shape[-1],
        lr=lr,
        weight_decay=weight_decay,
        decay_every=decay_every,
        objective=objective,
    )
    quiet_lightning()
    trainer = L.Trainer(
        max_steps=steps,
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        deterministic=True,
    )
    trainer.fit(module, feature_loader(features, valid, label, batch_size, seed, margin))
    learned: np.ndarray = module.weights.detach().numpy().copy()
    return learned
