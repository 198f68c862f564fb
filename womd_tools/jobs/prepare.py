"""Running a stage job from Python: what ``womd-prep [job=NAME] key=value...`` does, without
the command line, for callers such as ``train.py`` that prepare their data on first use."""

from __future__ import annotations

from collections.abc import Sequence

from womd_tools.jobs.compose import compose, job_synth_overrides
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.runner import run_job
from womd_tools.jobs.summary import StageSummary
from womd_tools.jobs.synth_job import compose_synth, run_synth


def prepare(overrides: Sequence[str]) -> tuple[PrepSettings, list[StageSummary]]:
    """Makes the synthetic world a job names (if any), then runs the job's stages; returns
    the settings and one summary per stage. Raises :class:`~womd_tools.errors.WomdError`
    with a one-line message for bad settings or input."""
    overrides = list(overrides)
    synth = job_synth_overrides(overrides)
    if synth is not None:
        progress = [o for o in overrides if o.startswith("progress=")]
        world = run_synth(compose_synth([*synth, *progress]))
        print(f"synth: {world}")
    settings = compose(overrides)
    return settings, run_job(settings)
