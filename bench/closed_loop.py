"""The synthetic closed loop's time per decision, as shipped against the loop before issue 46
(each decision's window built through a ``Scenario`` protobuf round trip, the proposals
projected on the AV's route with numpy's ``(M, T, P)`` distances), alternating in one run
on the same starts; the decisions of both are compared::

    .venv/bin/python bench/closed_loop.py [--rounds 3]

The planner with the planted cost and the world's rollouts (the closed loop's own oracle)
drives scenario 0 of every layout for 4 s from step 19 (4 decisions each)."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from cpbp.closed_loop import synthetic
from cpbp.closed_loop.drivers import Oracle, PlannerDriver
from cpbp.closed_loop.loop import LoopConfig
from womd_tools.cache.window import WindowSettings
from womd_tools.maps.context import MapConfig
from womd_tools.scenario.decode import scenario_from_proto
from womd_tools.synth import kernels
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.world import WorldConfig
from womd_tools.windows.extract import WindowConfig


def _numpy_nearest(points: np.ndarray, line: np.ndarray, first: int) -> np.ndarray:
    nearest: np.ndarray = first + np.argmin(
        np.linalg.norm(points[:, None] - line[None, first:], axis=-1), axis=-1
    )
    return nearest


@contextmanager
def before() -> Iterator[None]:
    """The loop as it was: the proto round trip per window, numpy's projection."""
    shipped_scenario, shipped_nearest = (
        synthetic.SyntheticWorld.scenario_now,
        synthetic.nearest_waypoints,
    )

    def through_proto(self: synthetic.SyntheticWorld, t: int):  # type: ignore[no-untyped-def]
        recording = self.recording_now(t)
        return scenario_from_proto(scenario_message(recording, np.random.default_rng(0)))

    synthetic.SyntheticWorld.scenario_now = through_proto  # type: ignore[method-assign]
    kernels.nearest_waypoints = _numpy_nearest
    try:
        yield
    finally:
        synthetic.SyntheticWorld.scenario_now = shipped_scenario  # type: ignore[method-assign]
        kernels.nearest_waypoints = shipped_nearest


def _drive(world: WorldConfig, settings: WindowSettings) -> tuple[float, int, list[int]]:
    driver = PlannerDriver(world.weight_vector / world.temperature, Oracle())
    started, decisions, choices = time.perf_counter(), 0, []
    for layout in world.layouts:
        run = synthetic.run_synthetic(
            driver, layout=layout, index=0, seed=5, settings=settings, world=world,
            loop=LoopConfig(duration_s=4.0),
        )  # fmt: skip
        decisions += len(run.decisions)
        choices += [d.choice for d in run.decisions]
    return time.perf_counter() - started, decisions, choices


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    world, settings = WorldConfig(), WindowSettings(WindowConfig(), MapConfig())
    _drive(world, settings)  # compiles the kernels, warms the caches
    rows = []
    for _ in range(args.rounds):
        with before():
            old, n, old_choices = _drive(world, settings)
        new, m, new_choices = _drive(world, settings)
        if n != m or old_choices != new_choices:
            raise SystemExit("the two loops decided differently")
        rows.append((old / n * 1000, new / m * 1000))
    print("| round | before (ms/decision) | now (ms/decision) | before / now |")
    print("|---|---:|---:|---:|")
    for k, (old, new) in enumerate(rows, 1):
        print(f"| {k} | {old:.0f} | {new:.0f} | {old / new:.2f}x |")


if __name__ == "__main__":
    main()
