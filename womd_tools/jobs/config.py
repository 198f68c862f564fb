"""The prep job's settings: typed, validated dataclasses, made from a composed
``conf/prep.yaml`` (:mod:`womd_tools.jobs.compose`), and the input files they name.

This module is the engine's leaf: it knows no stage; the stage registry
(:mod:`womd_tools.jobs.stage`) checks the stage names and says what each stage's config
hash covers.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, fields
from typing import Any

from womd_tools.configs import Range, check_ranges, checked, declared_ranges, typed, within
from womd_tools.errors import ConfigError
from womd_tools.io.output import Output
from womd_tools.jobs.executors import Executor, executor_from
from womd_tools.jobs.memory import WOMD_LONGEST_STEPS, Estimate, prep_estimate
from womd_tools.maps.context import MapConfig
from womd_tools.scenario.reader import LAYOUTS
from womd_tools.windows.extract import WindowConfig

_SPLIT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


PARQUET_CODECS = ("none", "snappy", "gzip", "brotli", "lz4", "zstd")
_CODEC_LEVELS = {"zstd": (1, 22), "gzip": (1, 9), "brotli": (0, 11)}


@dataclass(frozen=True, slots=True)
class ParquetSettings:
    compression: str = "zstd"
    compression_level: int = 3  # its range is the codec's (below)
    row_group_size: int = within(1, 1_000_000, default=256)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.compression not in PARQUET_CODECS:
            raise ValueError(
                f"compression must be one of {PARQUET_CODECS}, got {self.compression!r}"
            )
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
    memory_budget_gb: float | None = None  # None: half this machine's (jobs/memory.py)

    @property
    def table_source(self) -> Output:
        """Where the windows and maps tables are: ``tables=``, or ``out=``."""
        return self.tables if self.tables is not None else self.out

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ConfigError(f"layout must be one of {LAYOUTS}, got {self.layout!r}")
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
        self.memory_estimate().check(self.memory_budget_gb)

    def memory_estimate(self, num_steps: int = WOMD_LONGEST_STEPS) -> Estimate:
        """What one worker holds at once for scenarios of ``num_steps``, for the stages
        that make windows in memory."""
        with_maps = bool({"maps", "cache"} & set(self.stages))
        return prep_estimate(
            self.windows,
            self.maps if with_maps else None,
            row_group_size=self.parquet.row_group_size,
            splits=len(self.split_fractions),
            workers=self.pool.workers,
            num_steps=num_steps,
        )


def settings_from(raw: dict[str, Any]) -> PrepSettings:
    """The settings of a composed, resolved ``conf/prep.yaml``."""
    inputs = raw["input"] if isinstance(raw["input"], list) else [raw["input"]]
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
        windows=WindowConfig.of(raw["windows"]),
        maps=typed(MapConfig, raw["maps"], "maps"),
        split_fractions={
            str(k): checked(v, float, f"split.fractions.{k}") for k, v in fractions.items()
        },
        parquet=typed(ParquetSettings, raw["parquet"], "parquet"),
        dataset=_safe_name(str(raw["card"]["dataset"])),
        card_dir=str(raw["card"]["dir"]),
        tables=None if raw.get("tables") is None else Output.of(str(raw["tables"])),
        memory_budget_gb=scalars.memory_budget_gb,
    )


@dataclass(frozen=True, slots=True)
class _JobScalars:
    """The top-level settings of ``conf/prep.yaml`` that are plain values, checked strictly."""

    force: bool
    progress: bool
    verify: bool
    max_error_share: float = within(0, 1)
    max_record_bytes: int = within(1, 2**30)  # WOMD's records are a few MB
    memory_budget_gb: float | None = within(0, 100_000, default=None, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)


_JOB_SCALARS = tuple(f.name for f in fields(_JobScalars))


def _safe_name(name: str) -> str:
    if not name or not all(c.isalnum() or c in "._-" for c in name) or name.startswith("."):
        raise ConfigError(f"card.dataset {name!r}: use letters, digits, '.', '_' and '-'")
    return name


def setting_ranges() -> dict[str, Range]:
    """The declared range of every numeric setting of ``conf/prep.yaml``, by dotted key."""
    return (
        declared_ranges(_JobScalars)
        | declared_ranges(WindowConfig, "windows.")
        | declared_ranges(MapConfig, "maps.")
        | declared_ranges(ParquetSettings, "parquet.")
        | declared_ranges(Executor, "executor.")
    )
