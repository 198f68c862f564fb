"""Running a stage job: checks before any work, the plan, progress, and the summary."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from womd_tools.errors import InputError
from womd_tools.io.atomic import remove_temporaries
from womd_tools.jobs.cache_stage import cache_results, cache_tasks
from womd_tools.jobs.card_stage import write_card
from womd_tools.jobs.config import PrepSettings, expand_inputs
from womd_tools.jobs.lock import OutputLock
from womd_tools.jobs.manifest import InputIdentity, ShardEntry, read_entries
from womd_tools.jobs.shard import SCENARIO_STAGES, ShardTask, run_shard, shard_key


@dataclass
class StageSummary:
    stage: str
    shards: int = 0
    skipped: int = 0
    records: int = 0
    bad_records: int = 0
    windows: int = 0
    windows_run: int = 0  # made by this run, for the rate
    seconds: float = 0.0
    note: str = ""  # replaces the line for stages that are not about windows

    @property
    def error_share(self) -> float:
        return self.bad_records / self.records if self.records else 0.0

    def add(self, entry: ShardEntry, *, ran: bool) -> None:
        self.records += entry.records
        self.bad_records += entry.bad_records
        self.windows += entry.windows
        if ran:
            self.windows_run += entry.windows

    def line(self) -> str:
        if self.note:
            return self.note
        rate = self.windows_run / self.seconds if self.seconds > 0 else 0.0
        return (
            f"{self.stage}: {self.shards} shards ({self.shards - self.skipped} run, "
            f"{self.skipped} up to date), {self.records} records, {self.bad_records} "
            f"quarantined ({100 * self.error_share:.1f} %), {self.windows} windows "
            f"in {self.seconds:.1f} s ({rate:.1f} windows/s)"
        )


def _check_writable(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-probe"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise InputError(f"out={out}: cannot write there ({err.strerror or err})") from err


def _refuse_changed_config(settings: PrepSettings, stage: str) -> None:
    entries = read_entries(settings.out, stage)
    config_hash = settings.config_hash(stage)
    other = sorted({e.config_hash for e in entries.values()} - {config_hash})
    if other and not settings.force:
        raise InputError(
            f"{settings.out}: {stage} was built with config hash {other[0]}, this job's is "
            f"{config_hash}; use another out= or force=true to rebuild"
        )


def plan(
    settings: PrepSettings, stages: list[str], files: list[str]
) -> tuple[list[ShardTask], dict[str, int]]:
    """One task per shard with the scenario stages it is missing; skipped counts per stage."""
    keys = [shard_key(f) for f in files]
    if len(set(keys)) != len(keys):
        raise InputError("two inputs have the same file name; give them distinct names")
    entries = {stage: read_entries(settings.out, stage) for stage in stages}
    tasks, skipped = [], dict.fromkeys(stages, 0)
    for path, key in zip(files, keys, strict=True):
        identity = InputIdentity.of(path)
        todo = []
        for stage in stages:
            done = entries[stage].get(key)
            if not settings.force and done is not None and done.input == identity:
                skipped[stage] += 1
            else:
                todo.append(stage)
        if todo:
            tasks.append(
                ShardTask(stages=tuple(todo), input=identity, shard=key, settings=settings)
            )
    return tasks, skipped


def run_scenario_stages(
    settings: PrepSettings, stages: list[str], files: list[str]
) -> list[StageSummary]:
    """The stages that read TFRecords, all in one pass per shard."""
    summaries = {stage: StageSummary(stage=stage, shards=len(files)) for stage in stages}
    started = time.perf_counter()
    tasks, skipped = plan(settings, stages, files)
    redo = {(stage, t.shard) for t in tasks for stage in t.stages}
    for stage, summary in summaries.items():
        summary.skipped = skipped[stage]
        for entry in read_entries(settings.out, stage).values():
            if (stage, entry.shard) not in redo:
                summary.add(entry, ran=False)
    label = "+".join(stages)
    bar = tqdm(
        total=len(tasks), desc=label, unit="shard", disable=not settings.progress, file=sys.stderr
    )
    with bar:
        for result in settings.pool.run(run_shard, tasks):
            for entry in result.entries:
                summaries[entry.stage].add(entry, ran=True)
            first = summaries[stages[0]]
            rate = first.windows_run / max(time.perf_counter() - started, 1e-9)
            bar.set_postfix(records=first.records, windows=first.windows, per_s=f"{rate:.1f}")
            bar.update(1)
    for summary in summaries.values():
        summary.seconds = time.perf_counter() - started
    return list(summaries.values())


def run_cache(settings: PrepSettings, files: list[str]) -> StageSummary:
    started = time.perf_counter()
    shards = [shard_key(f) for f in files]
    tasks, skipped = cache_tasks(settings, shards)
    summary = StageSummary(stage="cache", shards=len(shards), skipped=skipped)
    redo = {t.shard for t in tasks}
    for entry in read_entries(settings.out, "cache").values():
        if entry.shard in shards and entry.shard not in redo:
            summary.add(entry, ran=False)
    for entry in cache_results(settings, tasks):
        summary.add(entry, ran=True)
    summary.seconds = time.perf_counter() - started
    return summary


def run_card(settings: PrepSettings) -> StageSummary:
    started = time.perf_counter()
    card = write_card(settings)
    summary = StageSummary(stage="card", shards=0)
    summary.seconds = time.perf_counter() - started
    summary.note = f"card: {card}"
    return summary


def run_job(settings: PrepSettings) -> list[StageSummary]:
    """Checks inputs and output, takes the lock, runs the stages in data-flow order."""
    files = expand_inputs(settings.inputs)
    _check_writable(settings.out)
    scenario_stages = [s for s in SCENARIO_STAGES if s in settings.stages]
    with OutputLock(settings.out):
        for stage in settings.stages:
            _refuse_changed_config(settings, stage)
        remove_temporaries(settings.out)
        summaries = run_scenario_stages(settings, scenario_stages, files) if scenario_stages else []
        if "cache" in settings.stages:
            summaries.append(run_cache(settings, files))
        if "card" in settings.stages:
            summaries.append(run_card(settings))
        return summaries
