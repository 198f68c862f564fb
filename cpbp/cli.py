"""The researcher programs, ``train.py`` / ``cpbp-train``, ``evaluate.py`` /
``cpbp-evaluate`` and ``study.py`` / ``cpbp-study``: Hydra apps over ``conf/`` (found from
the package, so an installed wheel works as a checkout does). Bad data, settings or
checkpoints end in one line, no traceback."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import NoReturn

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
    _lightning_logs_through_hydra()
    try:
        function(cfg.model.get("task"), "model.task")(cfg, output_dir)
    except WomdError as err:
        _fail("train.py", err)


@hydra.main(config_path=CONF, config_name="evaluate", version_base="1.3")
def evaluate(cfg: DictConfig) -> None:
    from cpbp.evaluation import run
    from womd_tools.errors import WomdError

    _lightning_logs_through_hydra()
    try:
        run(cfg)
    except WomdError as err:
        _fail("evaluate.py", err)


@hydra.main(config_path=CONF, config_name="study", version_base="1.3")
def study(cfg: DictConfig) -> None:
    from cpbp.study import Study, StudyStopped
    from womd_tools.errors import WomdError

    try:
        Study.of(cfg.study).run()
    except StudyStopped as err:
        print(f"study.py: {err}", file=sys.stderr)
        sys.exit(err.exit_status)
    except WomdError as err:
        _fail("study.py", err)


def _lightning_logs_through_hydra() -> None:
    """The ``lightning`` package gives its logger a console handler of its own, and its
    loggers propagate to the root's too, where Hydra prints and files every line: each
    INFO line came twice. Hydra's handlers alone are kept (its format, and train.log)."""
    import logging

    import lightning  # noqa: F401 (adds the handler this removes)

    own = logging.getLogger("lightning")
    if logging.getLogger().handlers:
        for handler in list(own.handlers):
            own.removeHandler(handler)


def _fail(program: str, err: Exception) -> NoReturn:
    """One line on stderr; the exit status is womd-prep's: 2 for a setting, 1 otherwise."""
    from womd_tools.errors import ConfigError

    print(f"{program}: error: {err}", file=sys.stderr)
    sys.exit(2 if isinstance(err, ConfigError) else 1)
