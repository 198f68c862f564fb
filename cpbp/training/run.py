"""What ``python train.py`` does with its composed config."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
from omegaconf import DictConfig, OmegaConf

from cpbp.data.cache import CacheError, cache_dir
from cpbp.data.module import CacheDataModule
from cpbp.training.cmp_module import CMPModule

MODEL_KEYS = ("dim", "modes", "heads", "ff", "dropout", "history_steps", "future_steps")


def ensure_cache(data: DictConfig) -> None:
    """Runs the data's ``prepare`` job (e.g. ``job=synth_small``) when its cache is missing."""
    try:
        cache_dir(Path(data.root), data.config_hash)
    except CacheError:
        if not data.get("prepare"):
            raise
        from womd_tools.cli.main import main as womd_prep

        print(f"no cache under {data.root}; running womd-prep {data.prepare}")
        if womd_prep([str(data.prepare)]) != 0:
            raise SystemExit(f"womd-prep {data.prepare} failed") from None


def build(cfg: DictConfig, output_dir: Path) -> tuple[L.Trainer, CMPModule, CacheDataModule]:
    L.seed_everything(cfg.seed, workers=True)
    model = {k: cfg.model[k] for k in MODEL_KEYS} | {"fusion": cfg.fusion.name}
    module = CMPModule(
        model, lr=cfg.model.lr, lr_step_epochs=cfg.model.lr_step_epochs, lr_gamma=cfg.model.lr_gamma
    )
    d = cfg.data
    data = CacheDataModule(
        d.root, d.config_hash, d.batch_size, d.num_workers, d.val_fraction, cfg.seed
    )
    loggers: list[Logger] = []
    if cfg.logger.csv:
        loggers.append(CSVLogger(output_dir, name="csv"))
    if cfg.logger.tensorboard:
        loggers.append(TensorBoardLogger(output_dir, name="tensorboard"))
    callbacks: list[Any] = [
        ModelCheckpoint(
            dirpath=output_dir / "checkpoints",
            monitor="val/min_ade",
            mode="min",
            save_last=True,
            filename="epoch{epoch:02d}-minade{val/min_ade:.3f}",
            auto_insert_metric_name=False,
        )
    ]
    if loggers:
        callbacks.append(LearningRateMonitor(logging_interval="epoch"))
    trainer_args: dict[str, Any] = OmegaConf.to_container(cfg.trainer, resolve=True)  # type: ignore[assignment]
    trainer = L.Trainer(
        **trainer_args, logger=loggers or False, callbacks=callbacks, default_root_dir=output_dir
    )
    return trainer, module, data


def train(cfg: DictConfig, output_dir: Path) -> dict[str, float]:
    ensure_cache(cfg.data)
    trainer, module, data = build(cfg, output_dir)
    trainer.fit(module, datamodule=data, ckpt_path=cfg.ckpt_path, weights_only=True)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    if cfg.test and len(data.test_set) > 0:
        for result in trainer.test(module, datamodule=data, verbose=False):
            metrics.update({k: float(v) for k, v in result.items()})
    print(OmegaConf.to_yaml(OmegaConf.create({"metrics": metrics, "output": str(output_dir)})))
    return metrics
