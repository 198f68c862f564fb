"""The numeric settings of ``train.py`` and ``evaluate.py`` that this project owns, each
with its range (:func:`womd_tools.configs.within`), checked before any data is prepared or
any network is built: a negative size or ``modes=0`` is one line naming the setting (exit
2), not a torch traceback minutes later.

The network's own settings are :class:`cpbp.models.cmp.CMPConfig`'s; each report declares
its settings beside its function (``Settings`` of its module); the Lightning trainer's are
Lightning's, which checks them itself.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, TypeVar

from omegaconf import DictConfig, OmegaConf

from womd_tools.configs import check_ranges, typed, within
from womd_tools.errors import ConfigError

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class Seed:
    seed: int = within(0, 2**32 - 1, default=0)  # Lightning's seed_everything: 32 bits

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, slots=True)
class DataSettings:
    """``data``: how the cache's windows are batched."""

    batch_size: int = within(1, 65_536, default=32)
    num_workers: int = within(0, 256, default=0)
    val_fraction: float = within(0, 0.9, default=0.1)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, slots=True)
class Optimisation:
    """``model=cmp``: the optimiser's settings beside the network's."""

    lr: float = within(0, 10, default=1e-3)  # 0: the initialisation, kept (a baseline)
    lr_step_epochs: int = within(1, 100_000, default=5)
    lr_gamma: float = within(0, 1, default=0.5, low_open=True)
    paired_weight: float = within(0, 1000, default=5.0)
    plan_lr_scale: float = within(0, 1000, default=10.0, low_open=True)
    route_weight: float = within(0, 1000, default=1.0)  # decoder=route: route score CE
    displacement_weight: float = within(0, 1000, default=1.0)  # the best mode's distance

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, slots=True)
class CostLearning:
    """``model=irl``."""

    max_windows: int = within(1, 10_000_000, default=2000)
    test_filter: str = "irl_eligible"

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.test_filter not in ("irl_eligible", "all"):
            raise ValueError(f"test_filter must be irl_eligible or all, got {self.test_filter!r}")


def settings_of(cls: type[T], node: Any, where: str, **given: Any) -> T:
    """``cls`` from the keys of a config group that are its fields (the group's other keys
    are other code's), every one type- and range-checked."""
    raw: dict[str, Any] = (
        OmegaConf.to_container(node, resolve=True)  # type: ignore[assignment]
        if isinstance(node, DictConfig)
        else dict(node or {})
    )
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    if missing := sorted(k for k in names & set(raw) if raw[k] == "???"):
        raise ConfigError(f"{where}.{missing[0]}: missing; give it on the command line")
    return typed(cls, {k: v for k, v in raw.items() if k in names}, where, **given)


@dataclass(frozen=True, slots=True)
class Common:
    """The settings every program reads, checked: the seed and the data's batching (None
    where the program has no ``data``)."""

    seed: int
    data: DataSettings | None


def check_common(cfg: DictConfig) -> Common:
    """:class:`Common` of a composed config, every setting type- and range-checked."""
    data = settings_of(DataSettings, cfg.data, "data") if cfg.get("data") is not None else None
    return Common(settings_of(Seed, cfg, "").seed, data)


@dataclass(frozen=True, slots=True)
class Training:
    """``train.py model=cmp``'s settings, checked before any data is prepared: the network
    (its one :class:`~cpbp.models.cmp.CMPConfig`), the optimiser and the common ones."""

    network: Any  # cpbp.models.cmp.CMPConfig (imported lazily: torch)
    optimisation: Optimisation
    common: Common


def training_settings(cfg: DictConfig) -> Training:
    from cpbp.models.cmp import CMPConfig

    given = {f.name: cfg.model[f.name] for f in fields(CMPConfig) if f.name in cfg.model}
    network = settings_of(CMPConfig, given | {"fusion": cfg.fusion._target_}, "model")
    return Training(network, settings_of(Optimisation, cfg.model, "model"), check_common(cfg))
