"""``womd-prep [job=NAME] [stage=NAME] key=value...``: run a stage job.

Besides its lines on stdout, a job writes ``<out>/summary.json`` for schedulers
(``jobs/summary.py``)."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from womd_tools.jobs.prepare import prepare
from womd_tools.jobs.summary import exit_status
from womd_tools.scenario.decode import COMPILED_READER_MISSING, compiled_reader_built


def main(overrides: Sequence[str]) -> int:
    if not compiled_reader_built():
        print(f"note: {COMPILED_READER_MISSING}", file=sys.stderr)
    settings, summaries = prepare(overrides)
    for summary in summaries:
        print(summary.line())
        if summary.error_share > settings.max_error_share:
            print(
                f"{summary.stage}: {summary.bad_records} of {summary.records} records bad, "
                f"above max_error_share={settings.max_error_share}; see "
                f"{settings.out.uri('quarantine')}/",
                file=sys.stderr,
            )
    print(f"output: {settings.out}")
    return exit_status(settings, summaries)
