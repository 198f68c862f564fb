"""``womd-prep synth out=DIR num_scenarios=N duration_s=20 seed=S [key=value...]``."""

from __future__ import annotations

from collections.abc import Sequence

from womd_tools.jobs.synth_job import compose_synth, run_synth


def main(overrides: Sequence[str]) -> int:
    settings = compose_synth(list(overrides))
    world = run_synth(settings)
    print(f"synth: {settings.num_scenarios} scenarios in {settings.num_shards} shards; {world}")
    return 0
