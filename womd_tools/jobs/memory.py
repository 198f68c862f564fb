"""What a job's settings ask of memory, estimated before the big allocations, against a
budget (``memory_budget_gb``; by default half of this machine's memory).

Ranges bound each setting alone; their products are what fill memory (windows x agents x
routes x waypoints; a world's agents x steps x proposals). A job whose estimate exceeds the
budget is refused in one line naming the settings that drive it, before any folder or array
is made: a typo (one extra zero) must not end in the kernel's OOM kill.

The estimates are upper bounds of what each worker holds at once, counted from the arrays'
shapes and dtypes (prep) and from the rows' measured size (synth); ``bench/estimates.py``
checks each against the peak it bounds (bench/README.md).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from womd_tools.errors import ConfigError
from womd_tools.maps.context import WAYPOINT_CHANNELS, MapConfig
from womd_tools.timing import STEP_S
from womd_tools.windows.extract import STATE_CHANNELS, WindowConfig

GIB = 2**30
MACHINE_SHARE = 0.5  # of the physical memory, the default budget
WOMD_LONGEST_STEPS = 199  # a 20 s training_20s scene: what a prep job must expect of its input
# A scenario's windows are counted three times at their peak: the dense grids, the values
# they are filled from and the Arrow table made of them (an upper bound: bench/estimates.py
# measured the peak at half the estimate).
SCENARIO_COPIES = 3
PROCESS_BASE_BYTES = 600 * 2**20  # numpy, pyarrow, the protos: a worker before any data


def machine_bytes() -> int:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def budget_bytes(memory_budget_gb: float | None) -> int:
    """The budget: the setting, or :data:`MACHINE_SHARE` of this machine's memory."""
    if memory_budget_gb is None:
        return int(machine_bytes() * MACHINE_SHARE)
    return int(memory_budget_gb * GIB)


@dataclass(frozen=True, slots=True)
class Estimate:
    """Bytes one worker needs, and the settings that drive it (for the refusal)."""

    what: str
    per_worker: int
    workers: int
    lower: Sequence[str]  # the settings whose lowering helps most, first

    @property
    def total(self) -> int:
        return self.per_worker * self.workers

    def check(self, memory_budget_gb: float | None) -> None:
        budget = budget_bytes(memory_budget_gb)
        if self.total > budget:
            whose = (
                "half of this machine's memory" if memory_budget_gb is None else "memory_budget_gb"
            )
            workers = f" ({self.workers} workers)" if self.workers > 1 else ""
            raise ConfigError(
                f"{self.what} would need about {self.total / GIB:.1f} GiB{workers}, above "
                f"the budget of {budget / GIB:.1f} GiB ({whose}); lower "
                f"{', '.join(self.lower)}, or raise memory_budget_gb"
            )


WAYPOINT_BYTES = sum(np.dtype(t).itemsize for t in WAYPOINT_CHANNELS.values())


def window_bytes(windows: WindowConfig, maps: MapConfig | None) -> int:
    """One window's dense arrays: the slots' states over history and future, and with
    ``maps`` every slot's routes (R x P waypoints) and crosswalks (C x Q points)."""
    slots = windows.num_slots
    steps = windows.history_steps + windows.future_steps
    total = slots * steps * (8 * len(STATE_CHANNELS) + 1)  # float64 at most, and valid
    if maps is not None:
        routes = maps.routes.max_routes * maps.routes.num_points * WAYPOINT_BYTES
        crosswalks = maps.max_crosswalks * maps.crosswalk_points * 16
        total += slots * (routes + crosswalks)
    return total


def prep_estimate(
    windows: WindowConfig,
    maps: MapConfig | None,
    *,
    row_group_size: int,
    splits: int,
    workers: int,
    num_steps: int = WOMD_LONGEST_STEPS,
) -> Estimate:
    """A prep worker: one scenario's windows (``num_steps`` long) being made, and the rows
    waiting for their row group in each split's stream."""
    per_scenario = max(len(windows.current_steps(num_steps)), 1)
    buffered = row_group_size * splits
    per_window = window_bytes(windows, maps)
    need = PROCESS_BASE_BYTES + per_window * (SCENARIO_COPIES * per_scenario + buffered)
    routes = ["maps.routes.max_routes", "maps.routes.length_m / spacing_m"] if maps else []
    lower = ["windows.num_agents", *routes, "parquet.row_group_size", "executor.workers"]
    return Estimate(f"prep of {num_steps}-step scenarios", need, workers, lower)


# A counterfactual row is Python lists: an agent's step ([x, y] and valid) takes about 160
# bytes, a plan step (4 floats) 128; measured with tracemalloc on rows the job makes.
AGENT_STEP_BYTES = 160
PLAN_STEP_BYTES = 128


def world_estimate(
    *,
    num_scenarios: int,
    num_steps: int,
    first_decision_step: int,
    replan_s: float,
    counterfactuals: int,
    num_agents: int,
    horizon_steps: int,
) -> Estimate:
    """``womd-prep synth``: the counterfactual rows of every decision of every scenario,
    which the job gathers before writing ``counterfactuals.parquet`` (each: the plan, and
    every observed agent's future under it). A scenario's own arrays are bounded by the
    ranges alone: at the ranges' worst (60 s, 2 arrivals/s per lane, 16 cyclists) a worker
    peaked at 0.47 GB (bench/README.md)."""
    # the decisions on the replanning grid (a safety check's redraw adds one now and then)
    decisions = 1 + max(num_steps - first_decision_step, 0) // max(round(replan_s / STEP_S), 1)
    per_row = horizon_steps * (num_agents * AGENT_STEP_BYTES + PLAN_STEP_BYTES)
    rows = num_scenarios * decisions * (counterfactuals + 1)
    return Estimate(
        f"a world of {num_scenarios} scenarios' counterfactual rows",
        PROCESS_BASE_BYTES + rows * per_row,
        1,
        ["num_scenarios", "counterfactuals", "windows.num_agents", "duration_s"],
    )
