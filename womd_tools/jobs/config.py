"""Composing ``conf/prep.yaml`` with Hydra overrides into typed, validated settings.

``conf/`` and ``jobs/`` are resolved from the package location (the repository root for
the editable install the README sets up), never from the current directory.
``WOMD_CONF_DIR`` / ``WOMD_JOBS_DIR`` point elsewhere.
"""

from __future__ import annotations

import glob
import hashlib
import json
import math
import os
import re
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, fields, is_dataclass
from pathlib import Path
from types import UnionType
from typing import Any, TypeVar, Union, get_args, get_origin, get_type_hints

from womd_tools.errors import ConfigError, InputError
from womd_tools.io.fs import file_identity, is_glob_candidate, is_tfrecord_name, list_tfrecords
from womd_tools.io.output import Output
from womd_tools.jobs.executors import Executor, executor_from
from womd_tools.maps.context import MapConfig
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.reader import LAYOUTS
from womd_tools.tables.schemas import SCHEMA_VERSION
from womd_tools.windows.extract import WindowConfig

REPO_ROOT = Path(__file__).resolve().parents[2]
T = TypeVar("T")
_SPLIT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


def conf_dir() -> Path:
    return Path(os.environ.get("WOMD_CONF_DIR", REPO_ROOT / "conf"))


def jobs_dir() -> Path:
    return Path(os.environ.get("WOMD_JOBS_DIR", REPO_ROOT / "jobs"))


def typed(cls: type[T], raw: Any, where: str, **given: Any) -> T:
    """The dataclass ``cls`` from a config mapping, every field's type checked strictly:
    booleans are ``true``/``false`` (never ``no`` or ``1``), integers are whole (``1.5`` is
    refused, not truncated), floats finite; nested dataclasses recurse; ``given`` fields are
    converted by the caller. Ranges are the dataclasses' own ``__post_init__`` checks. Every
    problem is one :class:`ConfigError` naming the setting."""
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
            values[name] = _checked(raw[name], hints[name], f"{prefix}{name}")
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        message = str(err)  # the lower layers' own checks may name the setting in full
        raise ConfigError(message if message.startswith(prefix) else prefix + message) from err


def _checked(value: Any, kind: Any, where: str) -> Any:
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
            _checked(k, key_kind, where): _checked(v, value_kind, f"{where}.{k}")
            for k, v in value.items()
        }
    if get_origin(kind) is tuple and isinstance(value, list | tuple):
        item = get_args(kind)[0]
        return tuple(_checked(v, item, where) for v in value)
    raise ConfigError(f"{where}: {value!r} is not a {kind}")


# The codecs pyarrow's Parquet writer takes, and the levels of those that have levels.
PARQUET_CODECS = ("none", "snappy", "gzip", "brotli", "lz4", "zstd")
_CODEC_LEVELS = {"zstd": (1, 22), "gzip": (1, 9), "brotli": (0, 11)}


@dataclass(frozen=True, slots=True)
class ParquetSettings:
    compression: str = "zstd"
    compression_level: int = 3
    row_group_size: int = 256

    def __post_init__(self) -> None:
        if self.compression not in PARQUET_CODECS:
            raise ValueError(
                f"compression must be one of {PARQUET_CODECS}, got {self.compression!r}"
            )
        if self.row_group_size < 1:
            raise ValueError(f"row_group_size must be at least 1, got {self.row_group_size}")
        low, high = _CODEC_LEVELS.get(self.compression, (self.compression_level,) * 2)
        if not low <= self.compression_level <= high:
            raise ValueError(
                f"compression_level must be in [{low}, {high}] for {self.compression}, "
                f"got {self.compression_level}"
            )

    def writer_options(self) -> dict[str, Any]:
        """Keyword arguments of the Parquet writer (``ParquetStream``)."""
        level = self.compression_level if self.compression in _CODEC_LEVELS else None
        return {
            "compression": self.compression,
            "compression_level": level,
            "row_group_size": self.row_group_size,
        }


@dataclass(frozen=True, slots=True)
class PrepSettings:
    stages: tuple[str, ...]
    inputs: tuple[str, ...]
    out: Output  # a local folder or an object-store prefix (io/output.py)
    layout: str
    force: bool
    max_error_share: float
    max_record_bytes: int
    progress: bool
    verify: bool  # a rerun checks the outputs' checksums too, not only their sizes
    pool: Executor  # where shard tasks run (conf/executor/*.yaml), validated once
    windows: WindowConfig
    maps: MapConfig
    split_fractions: dict[str, float]
    parquet: ParquetSettings
    dataset: str = "dataset"
    card_dir: str = "data_cards"  # a local folder or a bucket prefix
    tables: Output | None = None  # where the cache reads windows and maps; None: out

    @property
    def table_source(self) -> Output:
        """Where the windows and maps tables are: ``tables=``, or ``out=``."""
        return self.tables if self.tables is not None else self.out

    def __post_init__(self) -> None:
        from womd_tools.jobs.stage import registry  # the stages' modules import this one

        known = tuple(registry())
        if unknown := [s for s in self.stages if s not in known]:
            raise ConfigError(f"stage {unknown[0]!r} is not one of {known}")
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        if not 0.0 <= self.max_error_share <= 1.0:
            raise ConfigError(f"max_error_share must be in [0, 1], got {self.max_error_share}")
        if bad := [n for n in self.split_fractions if not _SPLIT_NAME.match(n)]:
            raise ConfigError(
                f"split name {bad[0]!r}: use letters, digits, '_' and '-' (it becomes a folder)"
            )
        fractions = list(self.split_fractions.values())
        if not fractions or min(fractions) < 0 or abs(sum(fractions) - 1.0) > 1e-9:
            raise ConfigError(f"split.fractions must be >= 0 and sum to 1, got {fractions}")
        if self.out.local is None and "cache" in self.stages:
            raise ConfigError(
                f"out={self.out}: the cache is memory-mapped, so it needs a local out= folder; "
                f"write the tables to the bucket without it (+stages=[windows,maps]), then "
                f"stage=cache tables={self.out} out=<local folder> input=<the same inputs>"
            )
        if self.tables is not None and set(self.stages) - {"cache", "card"}:
            raise ConfigError("tables= is for stage=cache and stage=card, which read tables")

    def config_hash(self, stage: str) -> str:
        """What the stage's output content depends on; not where it runs or how it is shown."""
        from womd_tools.jobs.stage import registry

        declared = registry()[stage]
        relevant: dict[str, object] = {
            "stage": stage,
            "schema_version": SCHEMA_VERSION,
            "layout": self.layout,
            "windows": asdict(self.windows),
            "split": self.split_fractions,
        }
        relevant |= {key: asdict(getattr(self, key)) for key in declared.hash_settings}
        relevant |= declared.hash_extra
        text = json.dumps(relevant, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _job_file(overrides: list[str]) -> tuple[Path, dict[str, Any]] | None:
    """The job file ``job=NAME`` names, loaded unresolved, or None without ``job=``."""
    from omegaconf import OmegaConf

    names = [o.split("=", 1)[1] for o in overrides if o.startswith("job=")]
    if not names:
        return None
    if len(names) > 1:
        raise ConfigError("give job= once")
    path = jobs_dir() / f"{names[0]}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in jobs_dir().glob("*.yaml"))
        raise ConfigError(f"no job {names[0]!r} (looked for {path}); known jobs: {known}")
    job = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    if not isinstance(job, dict) or not isinstance(job.get("overrides", []), list):
        raise ConfigError(f"{path}: a job file holds 'stages' and a list of 'overrides'")
    return path, {str(k): v for k, v in job.items()}


def job_synth_overrides(overrides: list[str]) -> list[str] | None:
    """The ``womd-prep synth`` overrides of the named job's ``synth`` section, if it has
    one: such a job first makes (or finds) the synthetic world it then prepares."""
    found = _job_file(overrides)
    if found is None or "synth" not in found[1]:
        return None
    path, job = found
    if not isinstance(job["synth"], list):
        raise ConfigError(f"{path}: 'synth' is a list of synth overrides")
    return [str(o) for o in job["synth"]]


def _job_overrides(overrides: list[str]) -> list[str]:
    """Expands ``job=NAME`` into the overrides that ``jobs/NAME.yaml`` lists (user's win)."""
    rest = [o for o in overrides if not o.startswith("job=")]
    found = _job_file(overrides)
    if found is None:
        return rest
    _, job = found
    stages = job.get("stages", ["windows"])
    job_overrides = [str(o) for o in job.get("overrides", [])]
    return [f"+stages=[{','.join(stages)}]", *job_overrides, *rest]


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
    """Every setting of ``conf/<config_name>.yaml`` with ``overrides`` (``job=NAME``
    expanded) and its value, by dotted key, unresolved (``???``: required; ``${out}/...``:
    follows another setting), for a command's ``--help``."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir
    from omegaconf import OmegaConf

    with _own_hydra(), initialize_config_dir(str(conf_dir()), version_base=None):
        cfg = hydra_compose(config_name, overrides=_job_overrides(overrides))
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


def compose(overrides: list[str]) -> PrepSettings:
    """The stage job settings of ``overrides`` (``job=NAME`` expanded)."""
    return _settings(compose_raw("prep", _job_overrides(overrides)))


def _settings(raw: dict[str, Any]) -> PrepSettings:
    inputs = raw["input"] if isinstance(raw["input"], list) else [raw["input"]]
    w = raw["windows"]
    try:
        types = tuple(ObjectType[str(t).upper()] for t in w["agent_types"])
    except KeyError as err:
        raise ConfigError(f"windows.agent_types: unknown type {err}") from err
    scalars = typed(_JobScalars, {k: raw[k] for k in _JOB_SCALARS}, "")
    stages = raw.get("stages") or [raw["stage"]]
    if not isinstance(stages, list) or not all(isinstance(x, str) for x in stages):
        raise ConfigError(f"stages must be a list of stage names, got {stages!r}")
    fractions = raw["split"]["fractions"]
    if not isinstance(fractions, dict):
        raise ConfigError(f"split.fractions must map split names to shares, got {fractions!r}")
    return PrepSettings(
        stages=tuple(stages),
        inputs=tuple(str(i) for i in inputs),
        out=Output.of(str(raw["out"])),
        layout=str(raw["layout"]),
        force=scalars.force,
        max_error_share=scalars.max_error_share,
        max_record_bytes=scalars.max_record_bytes,
        progress=scalars.progress,
        verify=scalars.verify,
        pool=executor_from(raw["executor"]),
        windows=typed(WindowConfig, w, "windows", agent_types=types),
        maps=typed(MapConfig, raw["maps"], "maps"),
        split_fractions={
            str(k): _checked(v, float, f"split.fractions.{k}") for k, v in fractions.items()
        },
        parquet=typed(ParquetSettings, raw["parquet"], "parquet"),
        dataset=_safe_name(str(raw["card"]["dataset"])),
        card_dir=str(raw["card"]["dir"]),
        tables=None if raw.get("tables") is None else Output.of(str(raw["tables"])),
    )


@dataclass(frozen=True, slots=True)
class _JobScalars:
    """The top-level settings of ``conf/prep.yaml`` that are plain values, checked strictly."""

    force: bool
    progress: bool
    verify: bool
    max_error_share: float
    max_record_bytes: int

    def __post_init__(self) -> None:
        if self.max_record_bytes < 1:
            raise ValueError(f"max_record_bytes must be at least 1, got {self.max_record_bytes}")


_JOB_SCALARS = tuple(f.name for f in fields(_JobScalars))


def _safe_name(name: str) -> str:
    if not name or not all(c.isalnum() or c in "._-" for c in name) or name.startswith("."):
        raise ConfigError(f"card.dataset {name!r}: use letters, digits, '.', '_' and '-'")
    return name


def expand_inputs(specs: tuple[str, ...]) -> list[str]:
    """Files named by paths, folders (their TFRecord shards) and globs (regular files, not
    hidden, not sidecars), sorted; the same local file under two names (a symlink, a
    repeated spec) is read once, with a warning."""
    files: list[str] = []
    for spec in specs:
        path = Path(spec)
        if "://" in spec:  # a pyarrow.fs URI: gs://, s3://, file://, ...
            matched = list_tfrecords(spec)
        elif path.is_dir():
            matched = sorted(
                str(p) for p in path.iterdir() if is_tfrecord_name(p.name) and p.is_file()
            )
        elif any(c in spec for c in "*?["):
            globbed = glob.glob(spec)  # noqa: PTH207 (absolute patterns too)
            matched = sorted(
                f for f in globbed if Path(f).is_file() and is_glob_candidate(Path(f).name)
            )
        else:
            matched = [spec] if path.exists() else []
        if not matched:
            raise InputError(f"input {spec}: no such file, or it matches no TFRecord files")
        files += matched
    empty = [f for f in files if file_identity(f)[0] == 0]
    if empty:
        raise InputError(f"input {empty[0]} is empty (0 bytes)")
    unique: dict[str, str] = {}  # the file itself -> the name it is read under
    for name in sorted(dict.fromkeys(f if "://" in f else str(Path(f)) for f in files)):
        real = name if "://" in name else os.path.realpath(name)
        if real in unique:
            print(
                f"womd-prep: warning: input {name} is the same file as {unique[real]}; read once",
                file=sys.stderr,
            )
            continue
        unique[real] = name
    return sorted(unique.values())
