"""What a stage reports when it ends: shards run and skipped, records, windows, time."""

from __future__ import annotations

from dataclasses import dataclass

from womd_tools.jobs.manifest import ShardEntry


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
