"""The unit of work: one input shard through the scenario stages (``windows``, ``maps``; see
``jobs/stage.py``) in one pass, outputs renamed into place, then one manifest entry per
stage. Runs in whichever process the executor picks; reads nothing global."""

from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from womd_tools import faults
from womd_tools.io.atomic import write_parquet_atomically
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
    with_metadata,
)
from womd_tools.tables.window_table import split_of
from womd_tools.windows.extract import windows_from_scenario

QUARANTINE_TABLE = "quarantine"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def shard_key(path: str) -> str:
    """A file-name-safe key for an input; data-derived strings never become raw paths."""
    name = _UNSAFE.sub("_", Path(path).name).lstrip(".")
    return name or "shard"


def split_output(stage: str, split: str, shard: str) -> str:
    return f"{stage}/{SPLIT_COLUMN}={split}/{shard}.parquet"


@dataclass(frozen=True, slots=True)
class ShardTask:
    stages: tuple[str, ...]  # scenario stages to produce for this shard
    input: InputIdentity
    shard: str
    settings: PrepSettings


@dataclass(frozen=True, slots=True)
class ShardResult:
    entries: tuple[ShardEntry, ...]


def run_shard(task: ShardTask) -> ShardResult:
    """Processes one shard; a crash at any point leaves it to be redone, never half-visible."""
    started = time.perf_counter()
    faults.fail_once(f"shard-{task.shard}")
    s, out = task.settings, task.settings.out
    for stage in task.stages:
        forget_entry(out, stage, task.shard)  # from here on the shard counts as not done
    from womd_tools.jobs.stage import registry  # its stage modules import this module

    stages = {name: registry()[name] for name in task.stages}
    tables: dict[str, dict[str, list[pa.Table]]] = {
        stage: {name: [] for name in s.split_fractions} for stage in task.stages
    }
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
        split = split_of(scenario.scenario_id, s.split_fractions)
        windows = windows_from_scenario(scenario, s.windows)
        for name, declared in stages.items():
            assert declared.rows is not None
            tables[name][split].append(
                declared.rows(scenario, windows, s, task.input.path, record.record_index)
            )

    quarantine = f"{QUARANTINE_TABLE}/{task.shard}.parquet"
    if bad:
        schema = with_metadata(QUARANTINE_SCHEMA, config_hash="", source=task.input.path)
        _write(out / quarantine, pa.Table.from_pylist(bad, schema=schema), s)
    else:
        (out / quarantine).unlink(missing_ok=True)
    checksum = file_checksum(task.input.path)
    entries = []
    for stage, by_split in tables.items():
        config_hash = s.config_hash(stage)
        make_schema = stages[stage].schema
        assert make_schema is not None
        schema = with_metadata(make_schema(s), config_hash=config_hash, source=task.input.path)
        outputs: dict[str, int] = {}
        for split, parts in by_split.items():
            relative = split_output(stage, split, task.shard)
            if not parts:
                (out / relative).unlink(missing_ok=True)  # left by an earlier run
                continue
            table = pa.concat_tables(parts).cast(schema)
            _write(out / relative, table, s)
            outputs[relative] = table.num_rows
        faults.checkpoint("before_manifest")
        entry = ShardEntry(
            stage=stage,
            shard=task.shard,
            input=task.input,
            input_crc32c=checksum,
            config_hash=config_hash,
            code_version=CODE_VERSION,
            outputs=outputs,
            records=records,
            bad_records=len(bad),
            windows=sum(outputs.values()),
            duration_s=round(time.perf_counter() - started, 3),
        )
        write_entry(out, entry)
        entries.append(entry)
        faults.checkpoint("after_manifest")
    return ShardResult(tuple(entries))


def _write(final: Path, table: pa.Table, s: PrepSettings) -> None:
    write_parquet_atomically(
        final,
        table,
        compression=s.parquet.compression,
        compression_level=s.parquet.compression_level,
        row_group_size=s.parquet.row_group_size,
    )
