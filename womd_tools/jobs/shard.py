"""The unit of work: one input shard through one stage, outputs renamed into place, then
its manifest entry. Runs in whichever process the executor picks; reads nothing global."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from womd_tools.io.atomic import write_parquet_atomically
from womd_tools.jobs import faults
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.manifest import (
    CODE_VERSION,
    InputIdentity,
    ShardEntry,
    file_checksum,
    forget_entry,
    write_entry,
)
from womd_tools.scenario.reader import read_scenarios
from womd_tools.tables.schemas import (
    QUARANTINE_SCHEMA,
    SPLIT_COLUMN,
    windows_schema,
    with_metadata,
)
from womd_tools.tables.window_table import split_of, windows_table
from womd_tools.windows.extract import windows_from_scenario

QUARANTINE_TABLE = "quarantine"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def shard_key(path: str) -> str:
    """A file-name-safe key for an input; data-derived strings never become raw paths."""
    name = _UNSAFE.sub("_", Path(path).name).lstrip(".")
    return name or "shard"


@dataclass(frozen=True, slots=True)
class ShardTask:
    stage: str
    input: InputIdentity
    shard: str
    settings: PrepSettings


@dataclass(frozen=True, slots=True)
class ShardResult:
    entry: ShardEntry


def run_shard(task: ShardTask) -> ShardResult:
    """Processes one shard; a crash at any point leaves it to be redone, never half-visible."""
    if task.stage != "windows":
        raise ValueError(f"unknown stage {task.stage!r}")
    started = time.perf_counter()
    s = task.settings
    out = s.out
    forget_entry(out, task.stage, task.shard)  # from here on the shard counts as not done
    config_hash = s.config_hash(task.stage)
    schema = with_metadata(
        windows_schema(s.windows), config_hash=config_hash, source=task.input.path
    )
    by_split: dict[str, list[pa.Table]] = {name: [] for name in s.split_fractions}
    bad: list[dict[str, object]] = []
    records = 0
    for record in read_scenarios(
        task.input.path, layout=s.layout, max_record_bytes=s.max_record_bytes
    ):
        records += 1
        faults.checkpoint("record")
        if record.error is not None:
            bad.append(
                {
                    "source_path": task.input.path,
                    "source_record": record.record_index,
                    "source_offset": record.offset,
                    "error_type": type(record.error).__name__,
                    "problem": record.error.problem,
                }
            )
            continue
        scenario = record.scenario
        assert scenario is not None
        windows = windows_from_scenario(scenario, s.windows)
        table = windows_table(scenario, windows, s.windows, task.input.path, record.record_index)
        by_split[split_of(scenario.scenario_id, s.split_fractions)].append(table)

    outputs: dict[str, int] = {}
    for split, tables in by_split.items():
        relative = f"{task.stage}/{SPLIT_COLUMN}={split}/{task.shard}.parquet"
        final = out / relative
        if not tables:
            final.unlink(missing_ok=True)  # left by an earlier run with other content
            continue
        table = pa.concat_tables(tables).cast(schema)
        _write(final, table, s)
        outputs[relative] = table.num_rows
    quarantine_relative = f"{QUARANTINE_TABLE}/{task.stage}/{task.shard}.parquet"
    if bad:
        table = pa.Table.from_pylist(bad, schema=with_metadata(
            QUARANTINE_SCHEMA, config_hash=config_hash, source=task.input.path
        ))  # fmt: skip
        _write(out / quarantine_relative, table, s)
        outputs[quarantine_relative] = table.num_rows
    else:
        (out / quarantine_relative).unlink(missing_ok=True)
    faults.checkpoint("before_manifest")
    entry = ShardEntry(
        stage=task.stage,
        shard=task.shard,
        input=task.input,
        input_crc32c=file_checksum(task.input.path),
        config_hash=config_hash,
        code_version=CODE_VERSION,
        outputs=outputs,
        records=records,
        bad_records=len(bad),
        windows=sum(n for k, n in outputs.items() if not k.startswith(QUARANTINE_TABLE)),
        duration_s=round(time.perf_counter() - started, 3),
    )
    write_entry(out, entry)
    faults.checkpoint("after_manifest")
    return ShardResult(entry)


def _write(final: Path, table: pa.Table, s: PrepSettings) -> None:
    write_parquet_atomically(
        final,
        table,
        compression=s.parquet.compression,
        compression_level=s.parquet.compression_level,
        row_group_size=s.parquet.row_group_size,
    )
