"""``womd-prep [job=NAME] [stage=NAME] key=value...``: run a stage job."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from womd_tools.jobs.prepare import prepare


def main(overrides: Sequence[str]) -> int:
    settings, summaries = prepare(overrides)
    failed = False
    for summary in summaries:
        print(summary.line())
        if summary.error_share > settings.max_error_share:
            print(
                f"{summary.stage}: {summary.bad_records} of {summary.records} records bad, "
                f"above max_error_share={settings.max_error_share}; see "
                f"{settings.out}/quarantine/",
                file=sys.stderr,
            )
            failed = True
    print(f"output: {settings.out}")
    return 1 if failed else 0
