"""The prep job's settings: typed, validated dataclasses, made from a composed
``conf/prep.yaml`` (:mod:`womd_tools.jobs.compose`), and the input files they name.

This module is the engine's leaf: it knows no stage; the stage registry
(:mod:`womd_tools.jobs.stage`) checks the stage names and says what each stage's config
hash covers.
"""

from __future__ import annotations

import glob
import os
import re
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

from womd_tools.configs import checked, typed
from womd_tools.errors import ConfigError, InputError
from womd_tools.io.fs import file_identity, is_glob_candidate, is_tfrecord_name, list_tfrecords
from womd_tools.io.output import Output
from womd_tools.jobs.executors import Executor, executor_from
from womd_tools.maps.context import MapConfig
from womd_tools.scenario.reader import LAYOUTS
from womd_tools.windows.extract import WindowConfig

_SPLIT_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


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
