"""What a stage reports when it ends: shards run and skipped, records, windows, time."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

from womd_tools import __version__
from womd_tools.jobs.manifest import ShardEntry

if TYPE_CHECKING:
    from womd_tools.jobs.config import PrepSettings

SUMMARY_FILE = "summary.json"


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


def exit_status(settings: PrepSettings, summaries: list[StageSummary]) -> int:
    """1 when a stage's share of bad records passes ``max_error_share``, else 0."""
    return int(any(s.error_share > settings.max_error_share for s in summaries))


def write_summary(settings: PrepSettings, summaries: list[StageSummary]) -> None:
    """``<out>/summary.json``: what a scheduler needs without parsing lines. A job removes
    the previous one when it starts (``jobs/runner.clean_up``) and writes this one when it
    ends, so one that is there describes the last job that ended."""
    document = {
        "tool": f"womd-prep {__version__}",
        "exit_status": exit_status(settings, summaries),
        "output": str(settings.out),
        "inputs": list(settings.inputs),
        "stages_asked": list(settings.stages),
        "finished_unix_s": round(time.time(), 3),
        "stages": [
            asdict(s) | {"run": s.shards - s.skipped, "error_share": s.error_share}
            for s in summaries
        ],
    }
    settings.out.write_bytes(SUMMARY_FILE, json.dumps(document, indent=1).encode() + b"\n")
