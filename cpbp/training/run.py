"""A Lightning trainer, the CMP module and the cache's data module from a composed
``train.py`` config: the network from ``model`` and ``fusion``, the loggers and callbacks
from the ``logger`` and ``callbacks`` groups (lists of ``_target_`` s)."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor
from omegaconf import DictConfig, OmegaConf

from cpbp.data.module import CacheDataModule
from cpbp.models.cmp import CMPConfig
from cpbp.parts import make
from cpbp.training.cmp_module import CMPModule


def network_settings(cfg: DictConfig) -> dict[str, Any]:
    """The ``model`` keys that are :class:`CMPConfig` fields, and the fusion's class."""
    given = {f.name: cfg.model[f.name] for f in fields(CMPConfig) if f.name in cfg.model}
    return given | {"fusion": cfg.fusion._target_}


def _entries(group: DictConfig | None) -> list[Any]:
    """A group's entries that are on (null or false turns one off)."""
    return [v for v in (group or {}).values() if v is not None and v is not False]


def loggers(cfg: DictConfig, output_dir: Path) -> list[Any]:
    return [make(node, save_dir=str(output_dir)) for node in _entries(cfg.get("logger"))]


def callbacks(cfg: DictConfig, output_dir: Path, *, logging: bool) -> list[Any]:
    """Each callback made; a relative ``dirpath`` is taken inside the run folder."""
    made = []
    for node in _entries(cfg.get("callbacks")):
        extra = {}
        if node.get("dirpath") is not None and not Path(node.dirpath).is_absolute():
            extra["dirpath"] = str(output_dir / node.dirpath)
        made.append(make(node, **extra))
    # Lightning refuses a learning-rate monitor without a logger to write to.
    return [c for c in made if logging or not isinstance(c, LearningRateMonitor)]


def build(cfg: DictConfig, output_dir: Path) -> tuple[L.Trainer, CMPModule, CacheDataModule]:
    L.seed_everything(cfg.seed, workers=True)
    module = CMPModule(
        network_settings(cfg),
        lr=cfg.model.lr,
        lr_step_epochs=cfg.model.lr_step_epochs,
        lr_gamma=cfg.model.lr_gamma,
        paired_weight=cfg.model.paired_weight,
        plan_lr_scale=cfg.model.plan_lr_scale,
        route_weight=cfg.model.get("route_weight", 1.0),
        displacement_weight=cfg.model.get("displacement_weight", 1.0),
    )
    d = cfg.data
    counterfactuals = d.get("counterfactuals")
    data = CacheDataModule(
        d.root,
        d.config_hash,
        d.batch_size,
        d.num_workers,
        d.val_fraction,
        cfg.seed,
        None if counterfactuals is None else str(counterfactuals),
        bool(d.get("counterfactual_training")),
    )
    made_loggers = loggers(cfg, output_dir)
    trainer_args: dict[str, Any] = OmegaConf.to_container(cfg.trainer, resolve=True)  # type: ignore[assignment]
    trainer = L.Trainer(
        **trainer_args,
        logger=made_loggers or False,
        callbacks=callbacks(cfg, output_dir, logging=bool(made_loggers)),
        default_root_dir=output_dir,
    )
    return trainer, module, data
