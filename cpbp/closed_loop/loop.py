"""The closed loop, one for every world: every ``replan_s`` a driver decides for the AV from
the window the cache would hold of the world now, the AV follows its choice, the world moves
on, and the next decision sees what the choice made of it.

A :class:`World` is what differs: the reactive synthetic world
(:class:`cpbp.closed_loop.synthetic.SyntheticWorld`) or a logged scene replayed
(:class:`cpbp.closed_loop.logs.LogWorld`). Each says what its scene is now as a
:class:`~womd_tools.scenario.types.Scenario` of the window's steps (the last ``T_h`` as a
sensor saw them, the AV's *mission* as its future), which :func:`window_now` builds into the
cache's arrays with :func:`womd_tools.cache.window.build_windows` and the settings of the
cache the driver learned from; each offers its own prediction of the other agents under any
plan (the *oracle*), follows a choice and advances a step. :func:`drive` is the loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import torch

from cpbp.closed_loop.drivers import WindowDriver
from cpbp.planning.predictors import Batch, Predictor
from womd_tools.behaviour.frenet import Proposals
from womd_tools.cache.window import WindowSettings, build_windows
from womd_tools.configs import check_ranges, within
from womd_tools.geometry import from_frame, to_frame, wrap_angle
from womd_tools.scenario.types import Scenario
from womd_tools.timing import steps


@dataclass(frozen=True, slots=True)
class LoopConfig:
    duration_s: float = within(0, 60, default=8.0, low_open=True)  # driven per run
    replan_s: float = within(0.1, 20, default=1.0)  # a decision this often

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def steps(self) -> int:
        return steps(self.duration_s)

    @property
    def replan_steps(self) -> int:
        return steps(self.replan_s)


@dataclass
class Decision:
    step: int
    proposals: Proposals  # (1, M, T) the driver chose among
    probabilities: np.ndarray  # (M,) its choice distribution
    choice: int
    valid: np.ndarray  # (M,) the proposals offered
    # what the synthetic world's planted driver would weigh at the same state:
    planted_probabilities: np.ndarray | None = None  # (M,) its choice distribution
    planted_cost: np.ndarray | None = None  # (M,) w.f with the planted weights
    planted_valid: np.ndarray | None = None  # (M,) the proposals the world offers


@dataclass(frozen=True)
class Window:
    """The window the cache would hold of the world now, as a batch of one."""

    batch: Batch  # the cache's arrays, as tensors
    slots: np.ndarray  # (S,) the world's agent row in each slot, -1 for padding
    pose: np.ndarray  # (3,) the AV's x, y, heading now, in the world's frame

    def to_world(self, xy: np.ndarray) -> np.ndarray:
        """AV-frame points ``(..., 2)`` in the world's frame."""
        return np.stack(from_frame(xy[..., 0], xy[..., 1], *self.pose), -1)

    def to_av(self, xy: np.ndarray, heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World-frame points ``(..., 2)`` and headings in the AV's frame."""
        x, y = to_frame(xy[..., 0], xy[..., 1], *self.pose)
        return np.stack([x, y], -1), wrap_angle(heading - self.pose[2])


class World(Protocol):
    """A scene an AV is driven through; its arrays hold what happened at every step so far
    (``(A, T)`` in its own frame, the AV in row ``av``)."""

    start_step: int  # the first decision
    loop: LoopConfig
    settings: WindowSettings  # what a driver's window is built with
    xy: np.ndarray  # (A, T, 2)
    heading: np.ndarray  # (A, T)
    speed: np.ndarray  # (A, T)
    valid: np.ndarray  # (A, T)
    decisions: list[Decision]

    @property
    def av(self) -> int: ...

    @property
    def end_step(self) -> int:
        """The last step driven to."""
        ...

    def scenario_now(self, t: int) -> Scenario:
        """The scene at step ``t`` as the window sees it: ``T_h + T_f`` steps, current
        ``T_h - 1``."""
        ...

    def oracle(self, window: Window, t: int) -> Predictor:
        """The world's own prediction of the window's agents under any plan."""
        ...

    def follow(self, window: Window, t: int, choice: int, proposals: Proposals) -> None:
        """The AV commits to ``proposals``' ``choice`` from step ``t`` on."""
        ...

    def decide(self, driver: Any, t: int) -> Decision:
        """``driver``'s decision at step ``t``, followed from then on: a
        :class:`~cpbp.closed_loop.drivers.WindowDriver` (:func:`decide_on_window`), or a
        driver of the world's own that sees the world itself."""
        ...

    def step(self, t: int) -> None:
        """From step ``t`` to ``t + 1``: the AV along its plan, the others as they drive."""
        ...


def window_now(world: World, t: int) -> Window:
    """The window at step ``t`` as the cache would hold it (:meth:`World.scenario_now`
    built by the cache's own builder)."""
    current = world.settings.windows.history_steps - 1
    built = build_windows(world.scenario_now(t), world.settings, at=[current])
    pose = np.array([*world.xy[world.av, t], world.heading[world.av, t]], float)
    return Window(
        {name: torch.from_numpy(a) for name, a in built.arrays.items()},
        built.windows.track_index[0].astype(np.int64),
        pose,
    )


def decide_on_window(world: World, driver: WindowDriver, t: int) -> Decision:
    """A window driver's decision at step ``t``: on the window of the world now, with the
    world's oracle; the world follows it."""
    window = window_now(world, t)
    chosen = driver.choose(window.batch, world.oracle(window, t))
    world.follow(window, t, chosen.choice, chosen.proposals)
    return Decision(
        t, chosen.proposals, chosen.probabilities, chosen.choice, chosen.proposals.valid[0]
    )


def drive(world: World, driver: Any | None) -> None:
    """``world`` from its start step to its end, ``driver`` deciding every ``replan_s``
    (None: nobody decides; the AV keeps what the world gives it)."""
    every = world.loop.replan_steps
    for t in range(world.start_step, world.end_step):
        if driver is not None and (t - world.start_step) % every == 0:
            world.decisions.append(world.decide(driver, t))
        world.step(t)
