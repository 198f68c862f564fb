"""The prep job's settings from ``conf/prep.yaml`` and a job file (``job=NAME``), composed
with Hydra overrides; the stage names checked against the registry."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from womd_tools.configs import compose_raw, jobs_dir
from womd_tools.errors import ConfigError
from womd_tools.jobs.config import PrepSettings, settings_from
from womd_tools.jobs.stage import check_stages


def _job_file(overrides: list[str]) -> tuple[Path, dict[str, Any]] | None:
    """The job file ``job=NAME`` names, loaded unresolved, or None without ``job=``."""
    from omegaconf import OmegaConf

    names = [o.split("=", 1)[1] for o in overrides if o.startswith("job=")]
    if not names:
        return None
    if len(names) > 1:
        raise ConfigError("give job= once")
    path = jobs_dir() / f"{names[0]}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in jobs_dir().glob("*.yaml"))
        raise ConfigError(f"no job {names[0]!r} (looked for {path}); known jobs: {known}")
    job = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    if not isinstance(job, dict) or not isinstance(job.get("overrides", []), list):
        raise ConfigError(f"{path}: a job file holds 'stages' and a list of 'overrides'")
    return path, {str(k): v for k, v in job.items()}


def job_synth_overrides(overrides: list[str]) -> list[str] | None:
    """The ``womd-prep synth`` overrides of the named job's ``synth`` section, if it has
    one: such a job first makes (or finds) the synthetic world it then prepares."""
    found = _job_file(overrides)
    if found is None or "synth" not in found[1]:
        return None
    path, job = found
    if not isinstance(job["synth"], list):
        raise ConfigError(f"{path}: 'synth' is a list of synth overrides")
    return [str(o) for o in job["synth"]]


def expand_job(overrides: list[str]) -> list[str]:
    """Expands ``job=NAME`` into the overrides that ``jobs/NAME.yaml`` lists (user's win)."""
    rest = [o for o in overrides if not o.startswith("job=")]
    found = _job_file(overrides)
    if found is None:
        return rest
    _, job = found
    stages = job.get("stages", ["windows"])
    job_overrides = [str(o) for o in job.get("overrides", [])]
    return [f"+stages=[{','.join(stages)}]", *job_overrides, *rest]


def compose(overrides: list[str]) -> PrepSettings:
    """The stage job settings of ``overrides`` (``job=NAME`` expanded)."""
    settings = settings_from(compose_raw("prep", expand_job(overrides)))
    check_stages(settings.stages)
    return settings
