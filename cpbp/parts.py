"""Making the swappable parts (fusions, predictors, rankers) from their ``_target_`` configs."""

from __future__ import annotations

from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from womd_tools.errors import ConfigError, WomdError
from womd_tools.jobs.config import conf_dir


def make(node: Any, **kwargs: Any) -> Any:
    """``hydra.utils.instantiate``, except that a part refusing its settings (a missing
    checkpoint, a wrong fusion) surfaces as its own one-line error, not Hydra's wrapper."""
    try:
        return instantiate(node, **kwargs)
    except InstantiationException as err:
        if isinstance(err.__cause__, WomdError):
            raise err.__cause__ from None
        raise


def group_option(group: str, name: str, **overrides: Any) -> Any:
    """``conf/<group>/<name>.yaml`` made, with ``overrides`` of its keys."""
    path = conf_dir() / group / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"no {group} {name!r} (looked for {path}); known: {known}")
    return make(OmegaConf.merge(OmegaConf.load(path), overrides))
