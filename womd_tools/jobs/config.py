"""Composing ``conf/prep.yaml`` with Hydra overrides into typed, validated settings.

``conf/`` and ``jobs/`` are resolved from the package location (the repository root for
the editable install the README sets up), never from the current directory.
``WOMD_CONF_DIR`` / ``WOMD_JOBS_DIR`` point elsewhere.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from womd_tools.errors import ConfigError, InputError
from womd_tools.io.fs import file_identity, list_tfrecords
from womd_tools.jobs.executors import Executor, executor_from
from womd_tools.maps.context import MapConfig
from womd_tools.maps.routes import RouteConfig
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.reader import LAYOUTS
from womd_tools.tables.schemas import SCHEMA_VERSION
from womd_tools.windows.extract import WindowConfig

REPO_ROOT = Path(__file__).resolve().parents[2]


def conf_dir() -> Path:
    return Path(os.environ.get("WOMD_CONF_DIR", REPO_ROOT / "conf"))


def jobs_dir() -> Path:
    return Path(os.environ.get("WOMD_JOBS_DIR", REPO_ROOT / "jobs"))


@dataclass(frozen=True, slots=True)
class ParquetSettings:
    compression: str = "zstd"
    compression_level: int = 3
    row_group_size: int = 256


@dataclass(frozen=True, slots=True)
class PrepSettings:
    stages: tuple[str, ...]
    inputs: tuple[str, ...]
    out: Path
    layout: str
    force: bool
    max_error_share: float
    max_record_bytes: int
    progress: bool
    pool: Executor  # where shard tasks run (conf/executor/*.yaml), validated once
    windows: WindowConfig
    maps: MapConfig
    split_fractions: dict[str, float]
    parquet: ParquetSettings
    dataset: str = "dataset"
    card_dir: Path = Path("data_cards")

    def __post_init__(self) -> None:
        from womd_tools.jobs.stage import registry  # the stages' modules import this one

        known = tuple(registry())
        if unknown := [s for s in self.stages if s not in known]:
            raise ConfigError(f"stage {unknown[0]!r} is not one of {known}")
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
        if not 0.0 <= self.max_error_share <= 1.0:
            raise ConfigError(f"max_error_share must be in [0, 1], got {self.max_error_share}")
        fractions = list(self.split_fractions.values())
        if not fractions or min(fractions) < 0 or abs(sum(fractions) - 1.0) > 1e-9:
            raise ConfigError(f"split.fractions must be >= 0 and sum to 1, got {fractions}")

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
    try:
        windows = WindowConfig(
            history_steps=int(w["history_steps"]),
            future_steps=int(w["future_steps"]),
            stride=int(w["stride"]),
            num_agents=int(w["num_agents"]),
            agent_types=types,
            max_distance_m=float(w["max_distance_m"]),
        )
        m = dict(raw["maps"])
        routes = RouteConfig(**m.pop("routes"))
        maps = MapConfig(routes=routes, **m)
    except (ValueError, TypeError) as err:
        raise ConfigError(str(err)) from err
    return PrepSettings(
        stages=tuple(raw.get("stages") or [raw["stage"]]),
        inputs=tuple(str(i) for i in inputs),
        out=Path(str(raw["out"])),
        layout=str(raw["layout"]),
        force=bool(raw["force"]),
        max_error_share=float(raw["max_error_share"]),
        max_record_bytes=int(raw["max_record_bytes"]),
        progress=bool(raw["progress"]),
        pool=executor_from(raw["executor"]),
        windows=windows,
        maps=maps,
        split_fractions={str(k): float(v) for k, v in raw["split"]["fractions"].items()},
        parquet=ParquetSettings(**raw["parquet"]),
        dataset=_safe_name(str(raw["card"]["dataset"])),
        card_dir=Path(str(raw["card"]["dir"])),
    )


def _safe_name(name: str) -> str:
    if not name or not all(c.isalnum() or c in "._-" for c in name) or name.startswith("."):
        raise ConfigError(f"card.dataset {name!r}: use letters, digits, '.', '_' and '-'")
    return name


def expand_inputs(specs: tuple[str, ...]) -> list[str]:
    """Files named by paths, directories (their ``*tfrecord*`` files) and globs, sorted."""
    files: list[str] = []
    for spec in specs:
        path = Path(spec)
        if "://" in spec:  # a pyarrow.fs URI: gs://, s3://, file://, ...
            matched = list_tfrecords(spec)
        elif path.is_dir():
            matched = sorted(str(p) for p in path.iterdir() if "tfrecord" in p.name and p.is_file())
        elif any(c in spec for c in "*?["):
            matched = sorted(glob.glob(spec))  # noqa: PTH207 (absolute patterns too)
        else:
            matched = [spec] if path.exists() else []
        if not matched:
            raise InputError(f"input {spec}: no such file, or it matches no TFRecord files")
        files += matched
    empty = [f for f in files if file_identity(f)[0] == 0]
    if empty:
        raise InputError(f"input {empty[0]} is empty (0 bytes)")
    return sorted(dict.fromkeys(f if "://" in f else str(Path(f)) for f in files))
