"""Running a stage job: checks before any work, the plan, progress, and the summary."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from womd_tools.errors import InputError
from womd_tools.io.atomic import remove_temporaries
from womd_tools.jobs.config import PrepSettings, expand_inputs
from womd_tools.jobs.executors import run_tasks
from womd_tools.jobs.lock import OutputLock
from womd_tools.jobs.manifest import InputIdentity, read_entries
from womd_tools.jobs.shard import ShardTask, shard_key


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

    @property
    def error_share(self) -> float:
        return self.bad_records / self.records if self.records else 0.0

    def line(self) -> str:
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


def plan(settings: PrepSettings, stage: str, files: list[str]) -> tuple[list[ShardTask], int]:
    """Tasks for the shards that are missing or stale; refuses a changed config."""
    entries = read_entries(settings.out, stage)
    config_hash = settings.config_hash(stage)
    if not settings.force:
        other = sorted({e.config_hash for e in entries.values()} - {config_hash})
        if other:
            raise InputError(
                f"{settings.out}: built with config hash {other[0]}, this job's is "
                f"{config_hash}; use another out= or force=true to rebuild"
            )
    keys = [shard_key(f) for f in files]
    if len(set(keys)) != len(keys):
        raise InputError("two inputs have the same file name; give them distinct names")
    tasks, skipped = [], 0
    for path, key in zip(files, keys, strict=True):
        identity = InputIdentity.of(path)
        done = entries.get(key)
        if not settings.force and done is not None and done.input == identity:
            skipped += 1
            continue
        tasks.append(ShardTask(stage=stage, input=identity, shard=key, settings=settings))
    return tasks, skipped


def run_stage(settings: PrepSettings, stage: str, files: list[str]) -> StageSummary:
    summary = StageSummary(stage=stage, shards=len(files))
    started = time.perf_counter()
    tasks, summary.skipped = plan(settings, stage, files)
    for entry in read_entries(settings.out, stage).values():
        if entry.shard not in {t.shard for t in tasks}:
            summary.records += entry.records
            summary.bad_records += entry.bad_records
            summary.windows += entry.windows
    bar = tqdm(
        total=len(tasks), desc=stage, unit="shard", disable=not settings.progress,
        file=sys.stderr,
    )  # fmt: skip
    with bar:
        for result in run_tasks(tasks, settings.executor, settings.workers):
            e = result.entry
            summary.records += e.records
            summary.bad_records += e.bad_records
            summary.windows += e.windows
            summary.windows_run += e.windows
            rate = summary.windows_run / max(time.perf_counter() - started, 1e-9)
            bar.set_postfix(records=summary.records, windows=summary.windows, per_s=f"{rate:.1f}")
            bar.update(1)
    summary.seconds = time.perf_counter() - started
    return summary


def run_job(settings: PrepSettings) -> list[StageSummary]:
    """Checks inputs and output, takes the lock, runs each stage in order."""
    files = expand_inputs(settings.inputs)
    _check_writable(settings.out)
    with OutputLock(settings.out):
        remove_temporaries(settings.out)
        return [run_stage(settings, stage, files) for stage in settings.stages]
