"""The cache stage: per shard, its windows and maps rows to AV-centric ``.npy``
(:mod:`womd_tools.cache.write` writes them): in the scenario pass from the rows in memory
when the pass makes both tables (:class:`CacheRows`), else from the Parquet tables.

Output: ``<out>/cache/<config_hash>/split=<split>/<shard>/<array>.npy`` plus ``index.parquet``
and ``<out>/cache/<config_hash>/layout.json``. A shard folder is written under a hidden
name and renamed into place whole; its manifest entry comes last. A shard is redone when
its upstream windows and maps entries change or its files are damaged.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

import pyarrow as pa

from womd_tools.cache.write import SplitArrays, index_schema, write_arrays, write_cache_layout
from womd_tools.errors import InputError
from womd_tools.io.atomic import remove_path, temporary_name
from womd_tools.io.output import local_folder
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.manifest import (
    CODE_VERSION,
    InputIdentity,
    ShardEntry,
    damage,
    forget_entry,
    read_entries,
    read_entry,
    shard_key,
    stamp,
    write_entry,
)
from womd_tools.jobs.stage import RowSink, Stage, config_hash
from womd_tools.jobs.summary import StageSummary
from womd_tools.tables.schemas import SPLIT_COLUMN

CACHE_TABLE = "cache"


def cache_root(settings: PrepSettings) -> Path:
    out = local_folder(settings.out, "the cache (memory-mapped arrays)")
    return out / CACHE_TABLE / config_hash(settings, "cache")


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


def _upstream_digest(entries: list[ShardEntry]) -> str:
    text = json.dumps([asdict(e) | {"duration_s": 0} for e in entries], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class CacheRows:
    """A shard's cache arrays built in the scenario pass, from the windows and maps rows in
    memory as each scenario makes them (the tables are not read back), into hidden folders
    that :func:`run_cache_shard` completes and renames into place."""

    def __init__(self, settings: PrepSettings, shard: str, windows_schema: pa.Schema) -> None:
        self.settings, self.shard = settings, shard
        self.index_schema = index_schema(windows_schema)
        self.splits: dict[str, tuple[Path, SplitArrays]] = {}  # split: (hidden folder, arrays)

    def add(self, split: str, rows: Mapping[str, pa.Table]) -> None:
        if split not in self.splits:
            final = cache_root(self.settings) / f"{SPLIT_COLUMN}={split}" / self.shard
            tmp = temporary_name(final)
            tmp.mkdir(parents=True)
            self.splits[split] = tmp, SplitArrays(tmp, self.settings.windows, self.settings.maps)
        self.splits[split][1].add(rows["windows"], rows["maps"])

    def finish(self, split: str, final: Path) -> int:
        """The split's folder completed and renamed to ``final``; its windows."""
        tmp, arrays = self.splits.pop(split)
        try:
            windows, _ = arrays.close(self.index_schema)
            shutil.rmtree(final, ignore_errors=True)
            tmp.rename(final)
        finally:
            remove_path(tmp)
        return windows

    def abort(self) -> None:
        for tmp, arrays in self.splits.values():
            arrays.abort()
            remove_path(tmp)
        self.splits.clear()


def _from_tables(task: CacheTask, split: str, final: Path) -> int:
    s = task.settings
    windows_file, maps_file = (_split_file(entry, split) for entry in task.tables)
    assert windows_file is not None
    assert maps_file is not None
    tmp = temporary_name(final)
    try:
        tmp.mkdir(parents=True)
        rows = write_arrays(tmp, s.table_source, windows_file, maps_file, s.windows, s.maps)
        shutil.rmtree(final, ignore_errors=True)
        tmp.rename(final)
    finally:
        remove_path(tmp)
    return rows


def run_cache_shard(task: CacheTask, built: CacheRows | None = None) -> ShardEntry:
    """The shard's cache from the arrays the scenario pass ``built``, or from its tables."""
    started = time.perf_counter()
    s = task.settings
    forget_entry(s.out, "cache", task.shard)
    root = cache_root(s)
    outputs: dict[str, int] = {}
    try:
        for split in s.split_fractions:
            final = root / f"{SPLIT_COLUMN}={split}" / task.shard
            if any(_split_file(entry, split) is None for entry in task.tables):
                shutil.rmtree(final, ignore_errors=True)
                continue
            if built is not None and split in built.splits:
                rows = built.finish(split, final)
            else:
                rows = _from_tables(task, split, final)
            outputs[final.relative_to(root.parents[1]).as_posix()] = rows  # <out>/cache/<hash>/
    finally:
        if built is not None:
            built.abort()  # what is left: splits the tables do not have
    entry = ShardEntry(
        stage="cache",
        shard=task.shard,
        input=task.input,
        input_crc32c=task.upstream,
        config_hash=config_hash(s, "cache"),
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


def write_layout(settings: PrepSettings) -> None:
    write_cache_layout(
        cache_root(settings), config_hash(settings, "cache"), settings.windows, settings.maps
    )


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


def cache_rows(settings: PrepSettings, shard: str, schemas: Mapping[str, pa.Schema]) -> CacheRows:
    return CacheRows(settings, shard, schemas["windows"])


def cache_after_pass(
    settings: PrepSettings, shard: str, lease: str | None, built: RowSink | None
) -> ShardEntry | None:
    """The shard's cache, right after the scenario pass made its tables (same worker), from
    the arrays it ``built`` when it made both tables. Their files need no damage check: this
    task has just written and stamped them, or the job's plan checked them before it left
    them as they were."""
    parts = [read_entry(settings.table_source, stage, shard) for stage in ("windows", "maps")]
    previous = read_entry(settings.out, "cache", shard)
    task = _task(settings, shard, parts, previous, lease, check_upstream=False)
    if task is None:
        if built is not None:
            built.abort()
        return None
    assert built is None or isinstance(built, CacheRows)  # the sink cache_rows made
    return run_cache_shard(task, built)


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
    row_sink=cache_rows,
)
