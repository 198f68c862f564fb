"""The loop: time, for any driver (:mod:`womd_tools.synth.driver`). At every step it lets
the caller look at the scene, asks the driver, commits to a new plan when there is one,
moves the AV along its plan and the world on."""

from __future__ import annotations

from collections.abc import Callable

from womd_tools.synth.driver import Commitment, Decision, Driver
from womd_tools.synth.scene import Scene


def drive(
    scene: Scene,
    driver: Driver,
    steps: int,
    on_step: Callable[[int], None] | None = None,
    on_decision: Callable[[Decision], None] | None = None,
) -> None:
    """Steps ``0 .. steps - 1`` of ``scene``: ``on_step(t)`` sees each (the last too),
    ``on_decision`` every new plan, before the world moves."""
    plan = Commitment()
    for t in range(steps):
        if on_step is not None:
            on_step(t)
        if t == steps - 1:
            break
        decision = driver.decide(scene, t, plan)
        if decision is not None:
            plan = Commitment(decision.script)
            if on_decision is not None:
                on_decision(decision)
        scene.tick(t, plan.target())
