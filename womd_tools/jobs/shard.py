"""The unit of work: one input shard through the scenario stages (``windows``, ``maps``; see
``jobs/stage.py``) in one pass, outputs renamed into place, then one manifest entry per
stage; then the job's follow-on stages for the shard (the cache). Runs in whichever
process the executor picks; reads nothing global."""

from __future__ import annotations

import time
from dataclasses import dataclass

import pyarrow as pa

from womd_tools import faults
from womd_tools.errors import ConfigError
from womd_tools.io.atomic import ParquetStream
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.manifest import (
    CODE_VERSION,
    InputIdentity,
    ShardEntry,
    file_checksum,
    forget_entry,
    stamp,
    write_entry,
)
from womd_tools.jobs.memory import WOMD_LONGEST_STEPS
from womd_tools.jobs.stage import RowSink, Stage, config_hash, registry
from womd_tools.scenario.reader import read_scenarios
from womd_tools.tables.schemas import (
    QUARANTINE_SCHEMA,
    SPLIT_COLUMN,
    with_metadata,
)
from womd_tools.tables.window_table import split_of
from womd_tools.windows.extract import windows_from_scenario

QUARANTINE_TABLE = "quarantine"


def split_output(stage: str, split: str, shard: str, attempt: str = "") -> str:
    """Where a shard's rows of one split go; ``attempt`` makes the name the attempt's own
    in an object store (``Output.attempt_tag``)."""
    return f"{stage}/{SPLIT_COLUMN}={split}/{shard}{attempt}.parquet"


@dataclass(frozen=True, slots=True)
class ShardTask:
    stages: tuple[str, ...]  # scenario stages to produce for this shard
    input: InputIdentity
    shard: str
    settings: PrepSettings
    lease: str | None = None  # the job's lock token; a shard commits only while it holds
    follow_on: tuple[str, ...] = ()  # folder stages to run for the shard next (stage.py)


@dataclass(frozen=True, slots=True)
class ShardResult:
    entries: tuple[ShardEntry, ...]


def run_shard(task: ShardTask) -> ShardResult:
    """Processes one shard; a crash at any point leaves it to be redone, never half-visible.

    Rows stream to their tables' temporaries in row groups as records are read, so memory
    stays bounded by a row group, not by the shard; each stage's files are renamed into
    place, stamped (size, CRC32C) and committed by its manifest entry, in stage order."""
    started = time.perf_counter()
    faults.fail_once(f"shard-{task.shard}")
    s, out = task.settings, task.settings.out
    for stage in task.stages:
        forget_entry(out, stage, task.shard)  # from here on the shard counts as not done

    stages_by_name = registry()
    stages = {name: stages_by_name[name] for name in task.stages}
    schemas = {}
    for name, declared in stages.items():
        assert declared.schema is not None
        schemas[name] = with_metadata(
            declared.schema(s), config_hash=config_hash(s, name), source=task.input.path
        )
    streams: dict[tuple[str, str], ParquetStream] = {}
    # follow-on stages whose every input table this pass makes get the rows as they come
    sinks = {
        name: declared.row_sink(s, task.shard, schemas)
        for name in task.follow_on
        if (declared := stages_by_name[name]).row_sink is not None
        and set(declared.upstream) <= set(stages)
    }
    attempt = out.attempt_tag()
    try:
        bad, records = _stream_rows(task, stages, schemas, streams, sinks, attempt)
        # one file per input, whatever the attempt: what a shard's bad records are
        # depends on its input alone, and a rewrite replaces the file whole
        quarantine = f"{QUARANTINE_TABLE}/{task.shard}.parquet"
        if bad:
            schema = with_metadata(QUARANTINE_SCHEMA, config_hash="", source=task.input.path)
            table = pa.Table.from_pylist(bad, schema=schema)
            out.write_parquet(quarantine, table, **s.parquet.writer_options())
        else:
            out.delete(quarantine)
        checksum = file_checksum(task.input.path)
        entries = []
        for stage in task.stages:
            outputs: dict[str, int] = {}
            for split in s.split_fractions:
                stream = streams.pop((stage, split), None)
                if stream is None:
                    if out.renames:  # left by an earlier run; in a store, collected
                        out.delete(split_output(stage, split, task.shard))
                    continue
                outputs[split_output(stage, split, task.shard, attempt)] = stream.commit()
            faults.checkpoint("before_manifest")
            entry = ShardEntry(
                stage=stage,
                shard=task.shard,
                input=task.input,
                input_crc32c=checksum,
                config_hash=config_hash(s, stage),
                code_version=CODE_VERSION,
                outputs=outputs,
                records=records,
                bad_records=len(bad),
                windows=sum(outputs.values()),
                duration_s=round(time.perf_counter() - started, 3),
                files=stamp(out, outputs),
            )
            write_entry(out, entry, task.lease)
            entries.append(entry)
            faults.checkpoint("after_manifest")
    except BaseException:
        for sink in sinks.values():
            sink.abort()
        raise
    finally:
        for stream in streams.values():
            stream.abort()
    for name in task.follow_on:
        follow_on = stages_by_name[name].follow_on
        assert follow_on is not None
        if (made := follow_on(s, task.shard, task.lease, sinks.get(name))) is not None:
            entries.append(made)
    return ShardResult(tuple(entries))


def _stream_rows(
    task: ShardTask,
    stages: dict[str, Stage],
    schemas: dict[str, pa.Schema],
    streams: dict[tuple[str, str], ParquetStream],
    sinks: dict[str, RowSink],
    attempt: str,
) -> tuple[list[dict[str, object]], int]:
    """Reads the shard, appending each scenario's rows to its (stage, split) stream and
    handing them to the ``sinks``; returns the bad records (for the quarantine table) and
    how many records there were."""
    s = task.settings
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
        if scenario.num_steps > WOMD_LONGEST_STEPS:  # the settings were checked for WOMD's
            try:
                s.memory_estimate(scenario.num_steps).check(s.memory_budget_gb)
            except ConfigError as err:
                raise ConfigError(
                    f"{task.input.path} record {record.record_index}: {err}"
                ) from None
        split = split_of(scenario.scenario_id, s.split_fractions)
        windows = windows_from_scenario(scenario, s.windows)
        rows = {}
        for name, declared in stages.items():
            assert declared.rows is not None
            key = (name, split)
            if key not in streams:
                streams[key] = s.out.parquet_stream(
                    split_output(name, split, task.shard, attempt),
                    schemas[name],
                    **s.parquet.writer_options(),
                )
            rows[name] = declared.rows(scenario, windows, s, task.input.path, record.record_index)
            streams[key].append(rows[name])
        for sink in sinks.values():
            sink.add(split, rows)
    return bad, records
