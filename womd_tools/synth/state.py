"""The state the world's step moves on: the vehicles' (:class:`State`) and the pedestrians'
(:class:`WalkerState`), named tuples of arrays that the compiled step
(:mod:`womd_tools.synth.kernels`) reads and returns by name. A leaf, so that the kernels,
the traffic and the pedestrians all import it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class State(NamedTuple):
    """``(M, A)`` arrays: the batch of worlds and their agents."""

    active: np.ndarray
    route: np.ndarray
    s: np.ndarray
    v: np.ndarray
    d: np.ndarray
    d_rate: np.ndarray
    change_start: np.ndarray  # d when the current lane change began
    change_age: np.ndarray  # seconds since it began, inf when none
    accel: np.ndarray

    def take(self, agents: np.ndarray) -> State:
        return State(*(field[:, agents] for field in self))

    def tile(self, m: int) -> State:
        return State(*(np.repeat(field, m, axis=0) for field in self))


class WalkerState(NamedTuple):
    """``(M, P)``: progress along the crossing (0 to 1), when it started and finished."""

    progress: np.ndarray
    started_at: np.ndarray  # inf until started
    finished_at: np.ndarray  # inf until across

    def tile(self, m: int) -> WalkerState:
        return WalkerState(*(np.repeat(field, m, axis=0) for field in self))
