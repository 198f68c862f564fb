"""What ``python train.py`` does with its composed config.

``model=cmp`` trains the CMP network (stage 1) with the ``fusion`` the config names;
``model=irl`` learns the planning cost (stage 2): the ``ranker`` fitted on the features of
the train split's IRL windows against the ``prediction`` model's futures (one planning run,
:mod:`cpbp.planning.run`), scored on the test split.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import lightning as L
from lightning.pytorch.callbacks import EarlyStopping, LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, Logger, TensorBoardLogger
from omegaconf import DictConfig, OmegaConf

from cpbp.data.cache import CacheError, cache_dir
from cpbp.data.module import CacheDataModule
from cpbp.parts import make
from cpbp.training.cmp_module import CMPModule
from cpbp.training.reactivity import ReactivityMonitor, describe

NETWORK_KEYS = (
    "dim",
    "modes",
    "heads",
    "ff",
    "dropout",
    "future_steps",
    "map_tokens",
    "route_stride",
    "plan_frame",
    "plan_stride",
    "plan_offset",
)


def ensure_cache(data: DictConfig) -> Path:
    """The data's cache folder; runs its ``prepare`` job (e.g. ``job=synth_small``) first when
    the cache is missing, as a function call inside this process."""
    try:
        return cache_dir(Path(data.root), data.config_hash)
    except CacheError:
        if not data.get("prepare"):
            raise
    from womd_tools.jobs.prepare import prepare

    print(f"no cache under {data.root}; running womd-prep {data.prepare}")
    prepare(str(data.prepare).split())
    return cache_dir(Path(data.root), data.config_hash)


def decisions_file(data: DictConfig) -> Path | None:
    """The data's decisions table (``data.decisions``: a synthetic world's), or None when
    every window is a decision."""
    path = data.get("decisions")
    return None if path is None else Path(path)


def checkpoint_callbacks(folder: Path) -> list[ModelCheckpoint]:
    """``best.ckpt`` (lowest ``val/min_ade``) and ``last.ckpt``, the state after every epoch:
    two callbacks, because one with a monitor writes ``last.ckpt`` only when its top-k file
    changes."""
    best = ModelCheckpoint(
        dirpath=folder,
        filename="best",
        monitor="val/min_ade",
        mode="min",
        save_top_k=1,
        enable_version_counter=False,
    )
    last = ModelCheckpoint(
        dirpath=folder, filename="last", save_top_k=1, enable_version_counter=False
    )
    return [best, last]


def build(cfg: DictConfig, output_dir: Path) -> tuple[L.Trainer, CMPModule, CacheDataModule]:
    L.seed_everything(cfg.seed, workers=True)
    network = {k: cfg.model[k] for k in NETWORK_KEYS} | {"fusion": cfg.fusion._target_}
    module = CMPModule(
        network,
        lr=cfg.model.lr,
        lr_step_epochs=cfg.model.lr_step_epochs,
        lr_gamma=cfg.model.lr_gamma,
        paired_weight=cfg.model.paired_weight,
        plan_lr_scale=cfg.model.plan_lr_scale,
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
    loggers: list[Logger] = []
    if cfg.logger.csv:
        loggers.append(CSVLogger(output_dir, name="csv"))
    if cfg.logger.tensorboard:
        loggers.append(TensorBoardLogger(output_dir, name="tensorboard"))
    callbacks: list[Any] = checkpoint_callbacks(output_dir / "checkpoints")
    patience = cfg.model.get("early_stopping_patience")
    if patience is not None:
        callbacks.append(EarlyStopping(monitor="val/min_ade", mode="min", patience=int(patience)))
    if loggers:
        callbacks.append(LearningRateMonitor(logging_interval="epoch"))
    every = cfg.model.get("reactivity_every_n_steps")
    if every is not None:
        callbacks.append(ReactivityMonitor(int(every)))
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
    monitors = [c for c in trainer.callbacks if isinstance(c, ReactivityMonitor)]  # type: ignore[attr-defined]
    reactivity = monitors[0].last if monitors else {}
    metrics.update(reactivity)
    if cfg.test and len(data.test_set) > 0:
        for result in trainer.test(module, datamodule=data, verbose=False):
            metrics.update({k: float(v) for k, v in result.items()})
    print(OmegaConf.to_yaml(OmegaConf.create({"metrics": metrics, "output": str(output_dir)})))
    if reactivity:  # the figure that says whether the network conditions, last
        print(f"reactivity at the end of training (validation): {describe(reactivity)}")
    return metrics


def train_irl(cfg: DictConfig, output_dir: Path) -> dict[str, float]:
    """The ranker's weights (``weights.json``, for costs) and its planning metrics on the
    test split (``metrics.json``), written to the run folder."""
    from cpbp.planning.run import run_planning

    if cfg.get("prediction") is None or cfg.get("ranker") is None:
        raise SystemExit(
            "model=irl needs prediction=cmp|noncond|ctrv|oracle and "
            "ranker=maxent|maxmargin|manual|idm_mobil|nn_classifier|nn_regressor"
        )
    folder = ensure_cache(cfg.data)
    predictor = make(cfg.prediction)
    ranker = make(cfg.ranker)
    run = run_planning(
        folder,
        predictor,
        {ranker.name: ranker},
        cfg.model.max_windows,
        cfg.model.test_filter,
        decisions=decisions_file(cfg.data),
    )
    result = run.metrics[ranker.name]
    output_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"test": result, "output": str(output_dir)}
    if hasattr(ranker, "named_weights"):
        summary["weights"] = ranker.named_weights()
        (output_dir / "weights.json").write_text(json.dumps(summary["weights"], indent=1))
    (output_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    print(OmegaConf.to_yaml(OmegaConf.create(summary)))
    return result
