"""``womd-prep [job=NAME] [stage=NAME] key=value...``: run a stage job."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from womd_tools.jobs.config import compose, job_synth_overrides
from womd_tools.jobs.runner import run_job


def main(overrides: Sequence[str]) -> int:
    synth = job_synth_overrides(list(overrides))
    if synth is not None:
        from womd_tools.synth.job import compose_synth, run_synth

        progress = [o for o in overrides if o.startswith("progress=")]
        world = run_synth(compose_synth([*synth, *progress]))
        print(f"synth: {world}")
    settings = compose(list(overrides))
    summaries = run_job(settings)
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
