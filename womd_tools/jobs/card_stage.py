"""The card stage: the output's data card (``womd_tools/jobs/card.py``). The writer and its
plotting and query libraries are imported when the stage runs, not when the registry
loads the stages (every pool worker does)."""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import TYPE_CHECKING

from womd_tools.jobs.stage import Stage
from womd_tools.jobs.summary import StageSummary

if TYPE_CHECKING:
    from womd_tools.jobs.config import PrepSettings
    from womd_tools.jobs.manifest import ShardEntry


def run_card(
    settings: PrepSettings,
    files: list[str],
    lease: str | None = None,
    done: Mapping[str, ShardEntry] | None = None,
) -> StageSummary:
    from womd_tools.jobs.card import write_card

    started = time.perf_counter()
    card = write_card(settings)
    summary = StageSummary(stage="card", shards=0)
    summary.seconds = time.perf_counter() - started
    summary.note = f"card: {card}"
    return summary


STAGE = Stage(name="card", upstream=("windows", "maps"), hash_settings=("maps",), run=run_card)
