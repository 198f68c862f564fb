"""What ``python train.py`` runs: the task ``model.task`` names, with the composed config and
the run folder.

- :func:`train_network` (``model=cmp``): the CMP network (stage 1) with the ``fusion`` the
  config names;
- :func:`learn_cost` (``model=irl``): the planning cost (stage 2), the ``ranker`` fitted on
  the features of the train split's IRL windows against the ``prediction`` model's futures
  (one planning run, :mod:`cpbp.planning.run`), scored on the test split.

Both first make the data's cache when it is missing (:func:`ensure_cache`): the one place
the training side calls the prep pipeline.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from cpbp.data.cache import CacheError, cache_dir
from cpbp.parts import make
from cpbp.planning.rankers import WEIGHTS_FILE
from cpbp.settings import CostLearning, check_common, settings_of, training_settings
from cpbp.training.reactivity import ReactivityMonitor, describe
from cpbp.training.run import build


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


def train_network(cfg: DictConfig, output_dir: Path) -> dict[str, float]:
    settings = training_settings(cfg)
    ensure_cache(cfg.data)
    trainer, module, data = build(cfg, output_dir, settings)
    trainer.fit(module, datamodule=data, ckpt_path=cfg.ckpt_path, weights_only=True)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
    monitors = [c for c in trainer.callbacks if isinstance(c, ReactivityMonitor)]  # type: ignore[attr-defined]
    reactivity = monitors[0].last if monitors else {}
    metrics.update(reactivity)
    if cfg.test and len(data.test_set) > 0:
        for result in trainer.test(module, datamodule=data, verbose=False):
            metrics.update({k: float(v) for k, v in result.items()})
    print(OmegaConf.to_yaml(OmegaConf.create({"metrics": metrics, "output": str(output_dir)})))
    if reactivity:  # the figures that say whether the network beats its baselines and
        # conditions on the plan, last
        print(f"at the end of training (validation): {describe(reactivity)}")
    return metrics


def learn_cost(cfg: DictConfig, output_dir: Path) -> dict[str, float]:
    """The ranker's weights (``weights.json``, for costs) and its planning metrics on the
    test split (``metrics.json``), written to the run folder."""
    from cpbp.planning.run import run_planning

    if cfg.get("prediction") is None or cfg.get("ranker") is None:
        raise SystemExit(
            "model=irl needs prediction=cmp|noncond|ctrv|oracle and "
            "ranker=maxent|maxmargin|manual|idm_mobil|nn_classifier|nn_regressor"
        )
    check_common(cfg)
    learning = settings_of(CostLearning, cfg.model, "model")
    folder = ensure_cache(cfg.data)
    predictor = make(cfg.prediction)
    ranker = make(cfg.ranker)
    run = run_planning(
        folder,
        predictor,
        {ranker.name: ranker},
        learning.max_windows,
        learning.test_filter,
        decisions=decisions_file(cfg.data),
    )
    result = run.metrics[ranker.name]
    output_dir.mkdir(parents=True, exist_ok=True)
    summary: dict[str, Any] = {"test": result, "output": str(output_dir)}
    if hasattr(ranker, "named_weights"):
        summary["weights"] = ranker.named_weights()
        (output_dir / WEIGHTS_FILE).write_text(json.dumps(summary["weights"], indent=1))
    (output_dir / "metrics.json").write_text(json.dumps(result, indent=1))
    print(OmegaConf.to_yaml(OmegaConf.create(summary)))
    return result
