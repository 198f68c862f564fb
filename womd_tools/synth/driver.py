"""The driver seam, after Waymax's actor / rollout split: a *driver* is a function of the
scene (and of the plan it committed to) that at each step returns a new plan or nothing;
the *loop* (:mod:`womd_tools.synth.loop`) owns time: it asks the driver, holds the committed
plan, moves the AV along it and the world on. The planted driver
(:mod:`womd_tools.synth.planted`) is one driver; the planner's closed loop
(``cpbp.closed_loop.synthetic``) plugs in another."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from womd_tools.synth.scene import Scene
from womd_tools.timing import STEP_S


@dataclass
class Decision:
    step: int
    script: tuple[np.ndarray, ...]  # the plan (s, d, v, d') along the AV's route, (T,) each


@dataclass
class Commitment:
    """The plan the AV follows and how many of its steps it has driven."""

    script: tuple[np.ndarray, ...] = ()
    since: int = 0

    def rest(self, horizon: int) -> tuple[np.ndarray, ...]:
        """The plan from now on, continued at its last speed and offset to ``horizon``
        steps (what lies just past the plan's end matters as much as what lies in it)."""
        s, d, v, d_rate = (p[self.since :] for p in self.script)
        more = horizon - len(s)
        if more <= 0:
            return s, d, v, d_rate
        ahead = s[-1] + v[-1] * STEP_S * np.arange(1, more + 1)
        return (
            np.concatenate([s, ahead]),
            np.concatenate([d, np.full(more, d[-1])]),
            np.concatenate([v, np.full(more, v[-1])]),
            np.concatenate([d_rate, np.zeros(more)]),
        )

    def target(self) -> tuple[np.ndarray, ...]:
        """The plan's ``(s, d, v, d')`` for this step; the clock moves on."""
        now = tuple(np.array([p[self.since]]) for p in self.script)
        self.since += 1
        return now


class Driver(Protocol):
    def decide(self, scene: Scene, t: int, plan: Commitment) -> Decision | None:
        """A new plan at step ``t``, or None to keep following ``plan``."""
        ...
