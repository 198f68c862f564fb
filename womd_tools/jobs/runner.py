"""Running a stage job: checks before any work, the plan, progress, and the summary."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from tqdm import tqdm

from womd_tools.errors import InputError
from womd_tools.io.atomic import remove_temporaries
from womd_tools.io.inputs import expand_inputs
from womd_tools.io.output import Output
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.executors import one_start_per_job
from womd_tools.jobs.lock import OutputLock
from womd_tools.jobs.manifest import (
    MANIFEST_DIR,
    InputIdentity,
    ShardEntry,
    collect_garbage,
    damage,
    read_entries,
    shard_key,
)
from womd_tools.jobs.shard import QUARANTINE_TABLE, ShardTask, run_shard
from womd_tools.jobs.stage import config_hash, registry
from womd_tools.jobs.summary import SUMMARY_FILE, StageSummary, write_summary
from womd_tools.synth.files import check_agrees


def owned_folders(settings: PrepSettings) -> list[Path]:
    """The folders under a local ``out=`` that stage jobs write; nothing else there is
    touched."""
    card = Output.of(settings.card_dir).local
    folders = [card] if card is not None else []
    if (out := settings.out.local) is not None:
        tables = [out / name for name in registry()]
        folders += [out / MANIFEST_DIR, out / QUARANTINE_TABLE, *tables]
    return folders


def clean_up(settings: PrepSettings) -> None:
    """What killed or failed attempts left: temporaries in a local folder, files that no
    entry lists in an object store (``jobs/manifest.collect_garbage``). Under the lock."""
    out = settings.out
    out.delete(SUMMARY_FILE)  # the last job's; this one writes its own when it ends
    remove_temporaries(owned_folders(settings), shallow=[out.local] if out.local else [])
    collect_garbage(out, [name for name, stage in registry().items() if stage.reads_scenarios])


def _refuse_changed_config(settings: PrepSettings, stage: str) -> None:
    entries = read_entries(settings.out, stage)
    current = config_hash(settings, stage)
    other = sorted({e.config_hash for e in entries.values()} - {current})
    if other and not settings.force:
        raise InputError(
            f"{settings.out}: {stage} was built with config hash {other[0]}, this job's is "
            f"{current}; use another out= or force=true to rebuild (stage={stage} "
            "force=true rebuilds this stage alone)"
        )


def plan(
    settings: PrepSettings, stages: list[str], files: list[str], lease: str | None = None
) -> tuple[list[ShardTask], dict[str, int]]:
    """One task per shard with the scenario stages it is missing or whose outputs are
    damaged (said in one line each); skipped counts per stage."""
    keys = [shard_key(f) for f in files]
    if len(set(keys)) != len(keys):
        raise InputError("two inputs have the same file name; give them distinct names")
    entries = {stage: read_entries(settings.out, stage) for stage in stages}
    follow_on = tuple(
        name
        for name, stage in registry().items()
        if name in settings.stages and stage.follow_on is not None
    )
    tasks, skipped = [], dict.fromkeys(stages, 0)
    for path, key in zip(files, keys, strict=True):
        identity = InputIdentity.of(path)
        todo = []
        for stage in stages:
            done = entries[stage].get(key)
            if not settings.force and done is not None and done.input == identity:
                if not (problem := damage(settings.out, done, checksums=settings.verify)):
                    skipped[stage] += 1
                    continue
                print(f"{stage}: shard {key}: {problem}; redoing it", file=sys.stderr)
            todo.append(stage)
        if todo:
            tasks.append(
                ShardTask(
                    stages=tuple(todo),
                    input=identity,
                    shard=key,
                    settings=settings,
                    lease=lease,
                    follow_on=follow_on,
                )
            )
    return tasks, skipped


def run_scenario_stages(
    settings: PrepSettings, stages: list[str], files: list[str], lease: str | None = None
) -> tuple[list[StageSummary], dict[str, dict[str, ShardEntry]]]:
    """The stages that read TFRecords, all in one pass per shard; their summaries, and by
    stage and shard the entries of the follow-on stages the pass ran too."""
    summaries = {stage: StageSummary(stage=stage, shards=len(files)) for stage in stages}
    started = time.perf_counter()
    tasks, skipped = plan(settings, stages, files, lease)
    redo = {(stage, t.shard) for t in tasks for stage in t.stages}
    for stage, summary in summaries.items():
        summary.skipped = skipped[stage]
        for entry in read_entries(settings.out, stage).values():
            if (stage, entry.shard) not in redo:
                summary.add(entry, ran=False)
    followed: dict[str, dict[str, ShardEntry]] = {}
    label = "+".join([*stages, *(tasks[0].follow_on if tasks else ())])
    bar = tqdm(
        total=len(tasks), desc=label, unit="shard", disable=not settings.progress, file=sys.stderr
    )
    with bar:
        for result in settings.pool.run(run_shard, tasks):
            for entry in result.entries:
                if entry.stage in summaries:
                    summaries[entry.stage].add(entry, ran=True)
                else:
                    followed.setdefault(entry.stage, {})[entry.shard] = entry
            first = summaries[stages[0]]
            rate = first.windows_run / max(time.perf_counter() - started, 1e-9)
            bar.set_postfix(records=first.records, windows=first.windows, per_s=f"{rate:.1f}")
            bar.update(1)
    for summary in summaries.values():
        summary.seconds = time.perf_counter() - started
    return list(summaries.values()), followed


def run_job(settings: PrepSettings) -> list[StageSummary]:
    """Checks the inputs, takes the output's lock (which checks the folder), runs the
    stages in data-flow order."""
    files = expand_inputs(settings.inputs)
    for given in settings.inputs:  # a synthetic world's windows are those it was made for
        if "://" not in given and Path(given).is_dir():
            check_agrees(Path(given), settings.windows, "input")
    chosen = [stage for name, stage in registry().items() if name in settings.stages]
    scenario_stages = [stage.name for stage in chosen if stage.reads_scenarios]
    with OutputLock(settings.out) as lock, one_start_per_job():
        for stage in settings.stages:
            _refuse_changed_config(settings, stage)
        clean_up(settings)
        try:
            summaries, followed = (
                run_scenario_stages(settings, scenario_stages, files, lock.lease)
                if scenario_stages
                else ([], {})
            )
            for folder_stage in chosen:
                if folder_stage.run is not None:
                    done = followed.get(folder_stage.name, {})
                    summary = folder_stage.run(settings, files, lock.lease, done)
                    if done:  # part of its work ran in the scenario pass
                        summary.seconds += summaries[0].seconds
                    summaries.append(summary)
        except BaseException:
            # Ctrl-C, SIGTERM, an error: the workers are stopped by now (executors.py);
            # what they were writing goes, the finished shards stay.
            clean_up(settings)
            raise
        collect_garbage(settings.out, scenario_stages)  # a redone shard's old files
        write_summary(settings, summaries)
        return summaries
