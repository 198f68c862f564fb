"""A Lightning trainer, the CMP module and the cache's data module from a composed
``train.py`` config: the network from ``model`` and ``fusion``, the loggers and callbacks
from the ``logger`` and ``callbacks`` groups (lists of ``_target_`` s)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor
from omegaconf import DictConfig, OmegaConf

from cpbp.data.cache import Layout, cache_dir
from cpbp.data.module import CacheDataModule
from cpbp.parts import make
from cpbp.quiet import quiet_lightning
from cpbp.settings import Training, training_settings
from cpbp.training.cmp_module import CMPModule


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


def build(
    cfg: DictConfig, output_dir: Path, settings: Training | None = None
) -> tuple[L.Trainer, CMPModule, CacheDataModule]:
    """The trainer, the module and the data module of ``cfg``, from its checked
    ``settings`` (:func:`cpbp.settings.training_settings` of ``cfg`` when not given); the
    network shaped by the data's cache, which must exist."""
    s = settings or training_settings(cfg)
    assert s.common.data is not None, "train.py always has data"
    d, batching = cfg.data, s.common.data
    network = s.network.shaped_by(Layout.read(cache_dir(Path(d.root), d.config_hash)))
    L.seed_everything(s.common.seed, workers=True)
    module = CMPModule(network, **asdict(s.optimisation))
    counterfactuals = d.get("counterfactuals")
    data = CacheDataModule(
        d.root,
        d.config_hash,
        batching.batch_size,
        batching.num_workers,
        batching.val_fraction,
        s.common.seed,
        None if counterfactuals is None else str(counterfactuals),
        bool(d.get("counterfactual_training")),
    )
    made_loggers = loggers(cfg, output_dir)
    trainer_args: dict[str, Any] = OmegaConf.to_container(cfg.trainer, resolve=True)  # type: ignore[assignment]
    quiet_lightning()
    trainer = L.Trainer(
        **trainer_args,
        logger=made_loggers or False,
        callbacks=callbacks(cfg, output_dir, logging=bool(made_loggers)),
        default_root_dir=output_dir,
    )
    return trainer, module, data
