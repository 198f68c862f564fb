"""Plausibility flags: per agent and window, whether its logged states break physical
bounds somewhere in the window (history and future), as a bit mask. Nothing is clipped;
the flags are columns (``agent_implausible``), counted in the data card, and
``windows.drop_implausible=true`` leaves flagged agents out of the slots.

Bounds per type (``ObjectType``), stated once here:

- ``SPEED``: the logged velocity above 45 m/s (vehicles and others), 20 m/s (cyclists),
  7 m/s (pedestrians);
- ``JUMP``: a position step between consecutive valid steps faster than that bound (a
  track that teleports);
- ``ACCELERATION``: the velocity change over 1 s above 12 m/s^2 (vehicles, others),
  8 m/s^2 (cyclists, pedestrians). Over 0.1 s WOMD's velocities are too noisy to judge
  (up to 69 m/s^2 for ordinary vehicles of the samples); over 1 s the samples' agents stay
  below 8.8.

Yaw rates are not flagged: headings of slow agents are noise in WOMD (pedestrians turn at
17 rad/s in the samples) and nothing physical bounds them for a pedestrian.
"""

from __future__ import annotations

from enum import IntFlag

import numpy as np

from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import Tracks
from womd_tools.timing import STEP_S

ACCELERATION_WINDOW_STEPS = 10  # 1 s


class Implausible(IntFlag):
    SPEED = 1
    JUMP = 2
    ACCELERATION = 4


SPEED_BOUND_MPS = {ObjectType.CYCLIST: 20.0, ObjectType.PEDESTRIAN: 7.0}
DEFAULT_SPEED_BOUND_MPS = 45.0
ACCELERATION_BOUND_MPS2 = {ObjectType.CYCLIST: 8.0, ObjectType.PEDESTRIAN: 8.0}
DEFAULT_ACCELERATION_BOUND_MPS2 = 12.0


def _per_type(types: np.ndarray, bounds: dict[ObjectType, float], default: float) -> np.ndarray:
    out = np.full(types.shape, default)
    for kind, bound in bounds.items():
        out[types == kind] = bound
    return out


def step_flags(tracks: Tracks) -> np.ndarray:
    """``(A, T)`` int8: the bounds each track breaks at each step."""
    speed_bound = _per_type(tracks.types, SPEED_BOUND_MPS, DEFAULT_SPEED_BOUND_MPS)[:, None]
    accel_bound = _per_type(tracks.types, ACCELERATION_BOUND_MPS2, DEFAULT_ACCELERATION_BOUND_MPS2)[
        :, None
    ]
    valid = tracks.valid
    flags = np.zeros(valid.shape, np.int8)
    speed = np.hypot(tracks.vx, tracks.vy)
    flags[valid & (speed > speed_bound)] |= Implausible.SPEED
    both = valid[:, 1:] & valid[:, :-1]
    step = np.hypot(np.diff(tracks.x, axis=1), np.diff(tracks.y, axis=1)) / STEP_S
    flags[:, 1:][both & (step > speed_bound)] |= Implausible.JUMP
    k = ACCELERATION_WINDOW_STEPS
    if valid.shape[1] > k:
        apart = valid[:, k:] & valid[:, :-k]
        change = np.hypot(
            tracks.vx[:, k:] - tracks.vx[:, :-k], tracks.vy[:, k:] - tracks.vy[:, :-k]
        )
        flags[:, k:][apart & (change / (k * STEP_S) > accel_bound)] |= Implausible.ACCELERATION
    return flags


def window_flags(flags: np.ndarray, first: np.ndarray, last: np.ndarray) -> np.ndarray:
    """``(W, A)``: per window (steps ``first..last`` inclusive, ``(W,)`` each) the OR of
    every track's step flags, by cumulative counts per bit."""
    out = np.zeros((first.shape[0], flags.shape[0]), np.int8)
    for bit in Implausible:
        counts = np.concatenate(
            [np.zeros((flags.shape[0], 1), np.int64), np.cumsum((flags & bit) > 0, axis=1)], axis=1
        )
        inside = counts[:, last + 1] - counts[:, first]  # (A, W)
        out[(inside > 0).T] |= bit
    return out
