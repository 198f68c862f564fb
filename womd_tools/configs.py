"""Where the settings live and how they are read: ``conf/`` composed with Hydra overrides,
and typed, strictly checked dataclasses made from the result.

``conf/`` (and the prep job files of ``jobs/``, the data card template) are found from the
package: beside it in a checkout (the editable install the README sets up), or inside it
in an installed wheel (``womd_tools/conf`` ...), never from the current directory.
``WOMD_CONF_DIR`` / ``WOMD_JOBS_DIR`` point elsewhere.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import MISSING, dataclass, field, fields, is_dataclass
from pathlib import Path
from types import UnionType
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

from womd_tools.errors import ConfigError

T = TypeVar("T")
_PACKAGE = Path(__file__).resolve().parent


def _resource(name: str, installed: str) -> Path:
    """``<checkout>/<name>`` beside the package, else the copy a wheel installs inside it."""
    beside = _PACKAGE.parent / name
    return beside if beside.is_dir() else _PACKAGE / installed


def conf_dir() -> Path:
    return Path(os.environ.get("WOMD_CONF_DIR", _resource("conf", "conf")))


def jobs_dir() -> Path:
    return Path(os.environ.get("WOMD_JOBS_DIR", _resource("jobs", "job_files")))


def card_template() -> Path:
    return _resource("data_cards", "card_template") / "template.md"


@dataclass(frozen=True, slots=True)
class Range:
    """The values a numeric setting may take, declared beside it (:func:`within`), shown by
    ``VERB --help`` and checked when the dataclass is made (:func:`check_ranges`, the
    first line of its ``__post_init__``), so :func:`typed` refuses it before anything else
    is made. The bounds cover
    what WOMD and the paper need (128 track slots, 20 s scenes), not what one machine holds:
    the memory a combination of settings needs is a separate check."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False  # the low bound itself is refused (a positive size)

    def holds(self, value: float) -> bool:
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return self.high is None or value <= self.high

    def __str__(self) -> str:
        low = "-inf" if self.low is None else _number(self.low)
        high = "inf" if self.high is None else _number(self.high)
        return f"{'(' if self.low_open else '['}{low}, {high}{')' if self.high is None else ']'}"


def _number(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else f"{value:g}"


def within(
    low: float | None,
    high: float | None,
    *,
    default: Any = MISSING,
    low_open: bool = False,
) -> Any:
    """A dataclass field whose value must lie in ``[low, high]`` (``(low, high]`` with
    ``low_open``; ``None``: unbounded on that side); for tuples, every item. The dataclass's
    ``__post_init__`` calls :func:`check_ranges` first."""
    return field(default=default, metadata={"range": Range(low, high, low_open)})


def check_ranges(settings: Any) -> None:
    """A ``ValueError`` naming the first field of the dataclass ``settings`` outside its
    declared range (:func:`typed` prefixes the group's name)."""
    for f in fields(settings):
        allowed = f.metadata.get("range")
        value = getattr(settings, f.name)
        for item in value if isinstance(value, tuple) else (value,):
            if allowed is not None and item is not None and not allowed.holds(item):
                raise ValueError(f"{f.name} must be in {allowed}, got {item!r}")


def declared_ranges(cls: type, prefix: str = "") -> dict[str, Range]:
    """Every range ``cls`` and the dataclasses it holds declare, by dotted setting name."""
    found: dict[str, Range] = {}
    hints = get_type_hints(cls)
    for f in fields(cls):
        if "range" in f.metadata:
            found[prefix + f.name] = f.metadata["range"]
        kind = hints[f.name]
        if is_dataclass(kind) and isinstance(kind, type):
            found |= declared_ranges(kind, f"{prefix}{f.name}.")
    return found


def typed(cls: type[T], raw: Any, where: str, **given: Any) -> T:
    """The dataclass ``cls`` from a config mapping, every field's type checked strictly:
    booleans are ``true``/``false`` (never ``no`` or ``1``), integers are whole (``1.5`` is
    refused, not truncated), floats finite; nested dataclasses recurse; ``given`` fields are
    converted by the caller; the declared ranges (:func:`within`) and the rules between
    fields are the dataclass's own ``__post_init__``. Every problem is one
    :class:`ConfigError` naming the setting."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: expected a group of settings, got {raw!r}")
    hints = get_type_hints(cls)
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    prefix = f"{where}." if where else ""
    if unknown := sorted(set(raw) - names - set(given)):
        raise ConfigError(f"{prefix}{unknown[0]}: no such setting")
    values: dict[str, Any] = dict(given)
    for name in names - set(given):
        if name in raw:
            values[name] = checked(raw[name], hints[name], f"{prefix}{name}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        message = str(err)  # the lower layers' own checks may name the setting in full
        raise ConfigError(message if message.startswith(prefix) else prefix + message) from err


def checked(value: Any, kind: Any, where: str) -> Any:
    if is_dataclass(kind) and isinstance(kind, type):
        return typed(kind, value, where)
    options = get_args(kind) if get_origin(kind) in (UnionType, Union) else (kind,)
    if value is None and type(None) in options:
        return None
    kind = next(k for k in options if k is not type(None))
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where} must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be a whole number, got {value!r}")
        return value
    if kind is float:
        if (
            isinstance(value, bool)
            or not isinstance(value, int | float)
            or not math.isfinite(value)
        ):
            raise ConfigError(f"{where} must be a finite number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where} must be text, got {value!r}")
        return value
    if get_origin(kind) is dict and isinstance(value, dict):
        key_kind, value_kind = get_args(kind)
        return {
            checked(k, key_kind, where): checked(v, value_kind, f"{where}.{k}")
            for k, v in value.items()
        }
    if get_origin(kind) is tuple and isinstance(value, list | tuple):
        item = get_args(kind)[0]
        return tuple(checked(v, item, where) for v in value)
    raise ConfigError(f"{where}: {value!r} is not a {kind}")


# The codecs pyarrow's Parquet writer takes, and the levels of those that have levels.


def compose_raw(config_name: str, overrides: list[str]) -> Any:
    """``conf/<config_name>.yaml`` with Hydra overrides, resolved to plain containers;
    every problem is one :class:`ConfigError` line."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from hydra.errors import HydraException
    from omegaconf import OmegaConf
    from omegaconf.errors import OmegaConfBaseException

    try:
        with _own_hydra(), initialize_config_dir(str(conf_dir()), version_base=None):
            cfg = hydra_compose(config_name, overrides=overrides)
        return OmegaConf.to_container(cfg, resolve=True, throw_on_missing=True)
    except (HydraException, OmegaConfBaseException) as err:
        first = str(err).strip().splitlines()[0]
        raise ConfigError(f"invalid configuration: {first}") from err


def settings_listing(config_name: str, overrides: list[str]) -> list[tuple[str, str]]:
    """Every setting of ``conf/<config_name>.yaml`` with ``overrides`` and its value, by
    dotted key, unresolved (``???``: required; ``${out}/...``: follows another setting), for
    a command's ``--help``."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with _own_hydra(), initialize_config_dir(str(conf_dir()), version_base=None):
        cfg = hydra_compose(config_name, overrides=overrides)
    listing: list[tuple[str, str]] = []

    def walk(node: object, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for key, value in node.items():
                walk(value, f"{prefix}{key}.")
        else:
            listing.append((prefix.rstrip("."), json.dumps(node) if node is None else str(node)))

    walk(OmegaConf.to_container(cfg, resolve=False), "")
    return listing


@contextmanager
def _own_hydra() -> Iterator[None]:
    """Composes beside a running Hydra app (``train.py`` preparing its data): the app's
    global Hydra instance is set aside while ``conf/`` is composed, then put back."""
    from hydra.core.global_hydra import GlobalHydra

    instance = GlobalHydra.instance()
    outer = instance.hydra if instance.is_initialized() else None
    instance.clear()
    try:
        yield
    finally:
        instance.clear()
        instance.hydra = outer
