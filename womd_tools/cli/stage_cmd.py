"""``womd-prep [job=NAME] [stage=NAME] key=value...``: run a stage job.

Besides its lines on stdout, a job writes ``<out>/summary.json`` for schedulers: the
command, the exit status and every stage's counts (``jobs/summary.py``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from womd_tools.jobs.prepare import prepare
from womd_tools.jobs.summary import write_summary


def main(overrides: Sequence[str]) -> int:
    settings, summaries = prepare(overrides)
    failed = False
    for summary in summaries:
        print(summary.line())
        if summary.error_share > settings.max_error_share:
            print(
                f"{summary.stage}: {summary.bad_records} of {summary.records} records bad, "
                f"above max_error_share={settings.max_error_share}; see "
                f"{settings.out.uri('quarantine')}/",
                file=sys.stderr,
            )
            failed = True
    status = 1 if failed else 0
    write_summary(settings.out, list(overrides), summaries, status)
    print(f"output: {settings.out}")
    return status
