"""The card stage: the output's data card (:mod:`womd_tools.cards`), from the tables'
committed files and the manifest's counts. The writer and its plotting and query libraries
are imported when the stage runs, not when the registry loads the stages (every pool
worker does)."""

from __future__ import annotations

import time
from collections.abc import Mapping

from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.manifest import CODE_VERSION, ShardEntry, committed_files, read_entries
from womd_tools.jobs.stage import Stage, config_hash
from womd_tools.jobs.summary import StageSummary


def run_card(
    settings: PrepSettings,
    files: list[str],
    lease: str | None = None,
    done: Mapping[str, ShardEntry] | None = None,
) -> StageSummary:
    from womd_tools.cards import CardInputs, write_card

    started = time.perf_counter()
    tables = settings.table_source
    entries = read_entries(tables, "windows")
    card = write_card(
        CardInputs(
            dataset=settings.dataset,
            card_dir=settings.card_dir,
            out=str(settings.out),
            inputs=settings.inputs,
            windows=settings.windows,
            maps=settings.maps,
            tables=tables,
            files={name: committed_files(tables, name) for name in ("windows", "maps")},
            hashes={name: config_hash(settings, name) for name in ("windows", "maps")},
            shards=len(entries),
            records=sum(e.records for e in entries.values()),
            bad_records=sum(e.bad_records for e in entries.values()),
            code_version=CODE_VERSION,
        )
    )
    summary = StageSummary(stage="card", shards=0)
    summary.seconds = time.perf_counter() - started
    summary.note = f"card: {card}"
    return summary


STAGE = Stage(name="card", upstream=("windows", "maps"), hash_settings=("maps",), run=run_card)
