"""The two researcher programs, ``train.py`` / ``cpbp-train`` and ``evaluate.py`` /
``cpbp-evaluate``: Hydra apps over ``conf/`` (found from the package, so an installed wheel
works as a checkout does). Bad data, settings or checkpoints end in one line, no traceback."""

from __future__ import annotations

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from womd_tools.configs import conf_dir

CONF = str(conf_dir())


@hydra.main(config_path=CONF, config_name="train", version_base="1.3")
def train(cfg: DictConfig) -> None:
    from cpbp.parts import function
    from womd_tools.errors import WomdError

    output_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        function(cfg.model.get("task"), "model.task")(cfg, output_dir)
    except WomdError as err:
        raise SystemExit(f"train.py: error: {err}") from None


@hydra.main(config_path=CONF, config_name="evaluate", version_base="1.3")
def evaluate(cfg: DictConfig) -> None:
    from cpbp.evaluation import run
    from womd_tools.errors import WomdError

    try:
        run(cfg)
    except WomdError as err:
        raise SystemExit(f"evaluate.py: error: {err}") from None
