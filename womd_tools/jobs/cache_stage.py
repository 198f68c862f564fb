"""The cache stage: per shard, its windows and maps Parquet rows to AV-centric ``.npy``.

Output: ``<out>/cache/<config_hash>/split=<split>/<shard>/<array>.npy`` plus ``index.parquet``
(scenario id and window index per row) and ``<out>/cache/<config_hash>/layout.json``
naming every array's shape, dtype and channels. A shard folder is written under a hidden
name and renamed into place whole; its manifest entry comes last. Arrays are built from
batches of windows and written into preallocated ``.npy`` files (the bytes ``np.save``
writes), so memory stays bounded by a batch, not by the shard.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from womd_tools import faults
from womd_tools.cache.build import build_arrays, column, same_windows
from womd_tools.cache.layout import cache_layout
from womd_tools.cache.packing import pack_routes, stored_layout
from womd_tools.cache.store import INDEX_FILE, Layout
from womd_tools.errors import InputError
from womd_tools.io.atomic import remove_path, temporary_name
from womd_tools.io.output import Output, local_folder
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.manifest import (
    CODE_VERSION,
    InputIdentity,
    ShardEntry,
    damage,
    forget_entry,
    read_entries,
    read_entry,
    stamp,
    write_entry,
)
from womd_tools.jobs.shard import shard_key
from womd_tools.jobs.stage import Stage
from womd_tools.jobs.summary import StageSummary
from womd_tools.tables.schemas import SPLIT_COLUMN

CACHE_TABLE = "cache"


def cache_root(settings: PrepSettings) -> Path:
    out = local_folder(settings.out, "the cache (memory-mapped arrays)")
    return out / CACHE_TABLE / settings.config_hash("cache")


def _split_file(entry: ShardEntry, split: str) -> str | None:
    """The committed file of a windows or maps entry for one split, None if it has none."""
    infix = f"/{SPLIT_COLUMN}={split}/"
    return next((r for r in entry.outputs if infix in r), None)


@dataclass(frozen=True, slots=True)
class CacheTask:
    shard: str
    input: InputIdentity
    upstream: str  # digest of the windows and maps entries the arrays come from
    settings: PrepSettings
    tables: tuple[ShardEntry, ShardEntry]  # the windows and maps entries, committed
    lease: str | None = None  # the job's lock token; a shard commits only while it holds


BATCH_WINDOWS = 16  # windows per batch: building takes ~2 MB of arrays per window


def _upstream_digest(entries: list[ShardEntry]) -> str:
    text = json.dumps([asdict(e) | {"duration_s": 0} for e in entries], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def run_cache_shard(task: CacheTask) -> ShardEntry:
    started = time.perf_counter()
    s = task.settings
    forget_entry(s.out, "cache", task.shard)
    root = cache_root(s)
    outputs: dict[str, int] = {}
    windows_entry, maps_entry = task.tables
    for split in s.split_fractions:
        final = root / f"{SPLIT_COLUMN}={split}" / task.shard
        windows_file = _split_file(windows_entry, split)
        maps_file = _split_file(maps_entry, split)
        if windows_file is None or maps_file is None:
            shutil.rmtree(final, ignore_errors=True)
            continue
        tmp = temporary_name(final)
        try:
            tmp.mkdir(parents=True)
            rows = _write_arrays(tmp, s.table_source, windows_file, maps_file, s)
            shutil.rmtree(final, ignore_errors=True)
            tmp.rename(final)
        finally:
            remove_path(tmp)
        outputs[final.relative_to(root.parents[1]).as_posix()] = rows  # <out>/cache/<hash>/...
    entry = ShardEntry(
        stage="cache",
        shard=task.shard,
        input=task.input,
        input_crc32c=task.upstream,
        config_hash=s.config_hash("cache"),
        code_version=CODE_VERSION,
        outputs=outputs,
        records=0,
        bad_records=0,
        windows=sum(outputs.values()),
        duration_s=round(time.perf_counter() - started, 3),
        files=stamp(s.out, outputs),
    )
    write_entry(s.out, entry, task.lease)
    return entry


def _write_arrays(
    folder: Path, tables: Output, windows_name: str, maps_name: str, s: PrepSettings
) -> int:
    """The shard's files and index into ``folder`` from its tables (local or in a bucket),
    which are closed after; returns the windows."""
    with (
        pq.ParquetFile(tables.path(windows_name), filesystem=tables.fs) as windows_parquet,
        pq.ParquetFile(tables.path(maps_name), filesystem=tables.fs) as maps_parquet,
    ):
        return _arrays_into(folder, windows_parquet, maps_parquet, tables.uri(windows_name), s)


def _arrays_into(
    folder: Path,
    windows_parquet: pq.ParquetFile,
    maps_parquet: pq.ParquetFile,
    where: str,
    s: PrepSettings,
) -> int:
    """Batch by batch (routes packed, ``womd_tools/cache/packing.py``)."""
    total = int(windows_parquet.metadata.num_rows)
    routes_total = int(column(maps_parquet.read(columns=["route_count"]), "route_count").sum())
    specs = {spec.name: spec for spec in stored_layout(s.windows, s.maps)}
    batches = zip(
        windows_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        maps_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        strict=False,
    )
    maps_whole: pa.Table | None = None  # only when the maps rows come in another order
    with ExitStack() as files:
        streams: dict[str, BinaryIO] = {}
        row = routes = 0
        for windows_batch, maps_batch in batches:
            windows = pa.Table.from_batches([windows_batch])
            maps = pa.Table.from_batches([maps_batch])
            if not same_windows(windows, maps):
                maps_whole = maps_whole if maps_whole is not None else maps_parquet.read()
                maps = maps_whole
            arrays = build_arrays(windows, maps, s.windows, s.maps)
            arrays |= pack_routes(arrays.pop("routes"), arrays.pop("routes_valid"), routes)
            routes += len(arrays["route_length"])
            for name, array in arrays.items():
                if name not in streams:
                    rows = routes_total if specs[name].per == "route" else total
                    streams[name] = files.enter_context(
                        _npy_stream(folder / f"{name}.npy", array.dtype, (rows, *array.shape[1:]))
                    )
                streams[name].write(np.ascontiguousarray(array).tobytes())
                faults.checkpoint("cache_array")
            row += windows.num_rows
        if (row, routes) != (total, routes_total):
            raise InputError(
                f"{where}: {row} windows and {routes} routes read, the tables say {total} "
                f"and {routes_total}"
            )
    if not streams:  # a split file with no windows: empty files of the layout's shapes
        for spec in specs.values():
            np.save(folder / f"{spec.name}.npy", np.zeros((0, *spec.shape), spec.dtype))
    index = windows_parquet.read(columns=["scenario_id", "window_index"])
    pq.write_table(index, folder / INDEX_FILE)
    return total


def _npy_stream(path: Path, dtype: np.dtype, shape: tuple[int, ...]) -> BinaryIO:
    """A ``.npy`` file opened for its rows to be appended in order: the header ``np.save``
    writes for an array of ``shape``, then the caller's bytes. Written this way rather
    than memory-mapped, the pages do not stay in the worker's resident set."""
    f = path.open("wb")
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(f, header)
    return f


def write_layout(settings: PrepSettings) -> None:
    w = settings.windows
    specs = cache_layout(w, settings.maps)
    Layout(
        config_hash=settings.config_hash("cache"),
        arrays={spec.name: spec for spec in specs},
        files={spec.name: spec for spec in stored_layout(w, settings.maps)},
        history_steps=w.history_steps,
        future_steps=w.future_steps,
        window_stride=w.stride,
    ).write(cache_root(settings))


def _task(
    settings: PrepSettings,
    shard: str,
    parts: list[ShardEntry | None],
    previous: ShardEntry | None,
    lease: str | None,
    *,
    check_upstream: bool = True,
) -> CacheTask | None:
    """The shard's cache task from its windows and maps entries, None if up to date;
    ``check_upstream`` looks for damage in their files first."""
    if any(p is None for p in parts):
        raise InputError(
            f"cache: shard {shard} has no finished windows and maps stages; run "
            "stage=windows and stage=maps first (or a job that chains them)"
        )
    windows, maps = (p for p in parts if p is not None)
    upstream = [windows, maps]
    for part in upstream if check_upstream else ():
        if problem := damage(settings.table_source, part, checksums=settings.verify):
            raise InputError(
                f"cache: shard {shard}: {problem}; rerun stage={part.stage} (it redoes "
                "the shard), then the cache"
            )
    digest = _upstream_digest(upstream)
    if not settings.force and previous is not None and previous.input_crc32c == digest:
        if not (problem := damage(settings.out, previous, checksums=settings.verify)):
            return None
        print(f"cache: shard {shard}: {problem}; redoing it", file=sys.stderr)
    return CacheTask(shard, windows.input, digest, settings, (windows, maps), lease)


def cache_tasks(
    settings: PrepSettings, shards: list[str], lease: str | None = None
) -> tuple[list[CacheTask], int]:
    tables = settings.table_source
    upstream = {stage: read_entries(tables, stage) for stage in ("windows", "maps")}
    done = read_entries(settings.out, "cache")
    tasks, skipped = [], 0
    for shard in shards:
        parts = [upstream[stage].get(shard) for stage in ("windows", "maps")]
        task = _task(settings, shard, parts, done.get(shard), lease)
        if task is None:
            skipped += 1
        else:
            tasks.append(task)
    return tasks, skipped


def cache_after_pass(settings: PrepSettings, shard: str, lease: str | None) -> ShardEntry | None:
    """The shard's cache, right after the scenario pass made its tables (same worker).
    Their files need no damage check: this task has just written and stamped them, or the
    job's plan checked them before it left them as they were."""
    parts = [read_entry(settings.table_source, stage, shard) for stage in ("windows", "maps")]
    previous = read_entry(settings.out, "cache", shard)
    task = _task(settings, shard, parts, previous, lease, check_upstream=False)
    return None if task is None else run_cache_shard(task)


def cache_results(settings: PrepSettings, tasks: list[CacheTask]) -> list[ShardEntry]:
    write_layout(settings)
    return list(settings.pool.run(run_cache_shard, tasks))


def run_cache(
    settings: PrepSettings,
    files: list[str],
    lease: str | None = None,
    done: Mapping[str, ShardEntry] | None = None,
) -> StageSummary:
    """The shards' caches the scenario pass did not make already (``done``)."""
    started = time.perf_counter()
    done = done or {}
    shards = [shard_key(f) for f in files]
    tasks, skipped = cache_tasks(settings, [s for s in shards if s not in done], lease)
    summary = StageSummary(stage="cache", shards=len(shards), skipped=skipped)
    redo = {t.shard for t in tasks} | set(done)
    for entry in read_entries(settings.out, "cache").values():
        if entry.shard in shards and entry.shard not in redo:
            summary.add(entry, ran=False)
    for entry in [*done.values(), *cache_results(settings, tasks)]:
        summary.add(entry, ran=True)
    summary.seconds = time.perf_counter() - started
    return summary


STAGE = Stage(
    name="cache",
    upstream=("windows", "maps"),
    hash_settings=("maps",),
    hash_extra={"cache_layout": "2"},  # 2: routes packed
    run=run_cache,
    follow_on=cache_after_pass,
)
