"""Making the swappable parts (fusions, predictors, rankers, loggers, callbacks) from their
``_target_`` configs, and finding the functions configs name (reports, training tasks)."""

from __future__ import annotations

import importlib
from typing import Any

from hydra.errors import InstantiationException
from hydra.utils import instantiate
from omegaconf import OmegaConf

from womd_tools.configs import conf_dir
from womd_tools.errors import ConfigError, WomdError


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


def function(node: Any, what: str) -> Any:
    """The function a config's ``_target_`` names (a report, a training task), imported."""
    target = str(node.get("_target_") or "") if node is not None else ""
    module_name, _, name = target.rpartition(".")
    if not module_name:
        raise ConfigError(f"{what}: no _target_ (module.function) names the function to run")
    try:
        found = getattr(importlib.import_module(module_name), name)
    except (ImportError, AttributeError) as err:
        raise ConfigError(f"{what}._target_ {target!r}: cannot import it ({err})") from None
    if not callable(found):
        raise ConfigError(f"{what}._target_ {target!r} is not a function")
    return found
