"""Running a stage job from Python: what ``womd-prep [job=NAME] key=value...`` does, without
the command line, for callers such as ``train.py`` that prepare their data on first use."""

from __future__ import annotations

from collections.abc import Sequence

from womd_tools.jobs.compose import compose, job_synth_overrides
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.runner import run_job
from womd_tools.jobs.summary import StageSummary


def prepare(overrides: Sequence[str]) -> tuple[PrepSettings, list[StageSummary]]:
    """Makes the synthetic world a job names (if any), for the job's windows, then runs the
    job's stages; returns the settings and one summary per stage. Raises
    :class:`~womd_tools.errors.WomdError` with a one-line message for bad settings or input."""
    overrides = list(overrides)
    synth = job_synth_overrides(overrides)
    settings = compose(overrides)
    if synth is not None:
        # Imported here: the simulation (and its compiled kernels) costs a job that makes no
        # world a third of a second to import.
        from womd_tools.jobs.synth_job import compose_synth, run_synth

        progress = [o for o in overrides if o.startswith("progress=")]
        made = compose_synth([*synth, *progress], windows=settings.windows)
        print(f"synth: {run_synth(made)}")
    return settings, run_job(settings)
