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
from cpbp.training.cmp_module import CMPModule, load_network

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


def train_irl(cfg: DictConfig, output_dir: Path) -> dict[str, float]:
    """Features of the train split's ``irl_eligible`` windows against ``prediction``'s
    futures (computed once), the cost weights by ``cost``, and the planning metrics on the
    test split; writes ``weights.json`` and ``metrics.json`` to the run folder."""
    import json

    import numpy as np

    from cpbp.data.cache import CacheSplit
    from cpbp.planning.evaluate import metrics, scored_windows
    from cpbp.planning.irl import fit_weights
    from womd_tools.behaviour.features import FEATURE_NAMES

    ensure_cache(cfg.data)
    if cfg.get("prediction") is None or cfg.get("cost") is None:
        raise SystemExit(
            "model=irl needs prediction=cmp|noncond|ctrv|oracle and cost=maxent|maxmargin|manual"
        )
    folder = cache_dir(Path(cfg.data.root), cfg.data.config_hash)
    train_split, test_split = CacheSplit(folder, "train"), CacheSplit(folder, "test")
    eligible = np.flatnonzero(train_split.array("irl_eligible"))
    rows = eligible[: cfg.model.max_windows]
    network = load_network(cfg.prediction.checkpoint) if cfg.prediction.checkpoint else None
    fit = scored_windows(train_split, rows, cfg.prediction.name, network)
    if cfg.cost.name == "manual":
        weights = np.ones(len(FEATURE_NAMES))
    else:
        weights = fit_weights(
            fit["features"],
            fit["valid"],
            fit["label"],
            steps=cfg.model.steps,
            batch_size=cfg.model.batch_size,
            weight_decay=cfg.model.weight_decay,
            objective=cfg.cost.name,
            seed=cfg.seed,
        )
    test_rows = np.arange(min(len(test_split), cfg.model.max_windows))
    result = metrics(weights, scored_windows(test_split, test_rows, cfg.prediction.name, network))
    output_dir.mkdir(parents=True, exist_ok=True)
    (output_dir / "weights.json").write_text(
        json.dumps(dict(zip(FEATURE_NAMES, weights.tolist(), strict=True)), indent=1)
    )
    (output_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    print(
        OmegaConf.to_yaml(
            OmegaConf.create(
                {
                    "weights": dict(zip(FEATURE_NAMES, weights.tolist(), strict=True)),
                    "test": result,
                    "output": str(output_dir),
                }
            )
        )
    )
    return result
