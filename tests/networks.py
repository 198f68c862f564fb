"""CMP checkpoints for tests that need a real one: a few real Lightning steps of
``experiment=smoke`` on a prepared cache (seconds), not a network to judge behaviour by."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir

from cpbp.tasks import train_network
from womd_tools.configs import conf_dir


def smoke_checkpoint(cache_root: Path, run: Path, fusion: str, *overrides: str) -> str:
    """Trains ``fusion`` on ``cache_root``'s cache into ``run``; its ``last.ckpt``."""
    with initialize_config_dir(str(conf_dir()), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                "experiment=smoke",
                f"fusion={fusion}",
                f"data.root={cache_root}",
                "data.prepare=null",
                "logger.tensorboard=false",
                "test=false",
                *overrides,
            ],
        )
    train_network(cfg, run)
    return str(run / "checkpoints" / "last.ckpt")
