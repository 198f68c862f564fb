"""Counterfactual ground truth: the other agents' futures under AV plans that were not taken.

A synthetic world stores, at each decision window, the observed agents' futures under the
chosen proposal and a few others (``counterfactuals.parquet``, AV frame of the window, agents
by track id; see :mod:`womd_tools.jobs.synth_job`). Here they are joined to a cache split's
rows (by scenario and window, the window's current step being the decision step) and slots
(by the windows table's ``agent_id``), so that a network can be scored under plans the AV did
not take, as planning uses it.

An agent *interacts* in a window when its stored futures end more than
``INTERACTING_SPAN_M`` apart across the stored plans (the world's definition of
:mod:`womd_tools.synth.interaction`, over the stored plans instead of all proposals).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from womd_tools.cache.store import CacheSplit
from womd_tools.errors import InputError
from womd_tools.synth.interaction import INTERACTING_SPAN_M
from womd_tools.tables.content import read_table


@dataclass(frozen=True)
class Counterfactuals:
    """``W`` decision windows of a split with ``K`` stored plans each (the chosen first)."""

    rows: np.ndarray  # (W,) the windows' rows in the cache split
    plan: np.ndarray  # (W, K, T, 4) x, y, heading, speed in the AV frame
    plan_valid: np.ndarray  # (W, K) False where fewer plans were stored
    chosen: np.ndarray  # (W, K) the plan the AV took
    future: np.ndarray  # (W, K, S, T, 2) per cache slot (slot 0, the AV, unused)
    future_valid: np.ndarray  # (W, K, S, T)

    def __len__(self) -> int:
        return len(self.rows)

    def among(self, rows: np.ndarray) -> Counterfactuals:
        """The windows whose cache rows are among ``rows``."""
        keep = np.isin(self.rows, rows)
        return Counterfactuals(*(getattr(self, f)[keep] for f in self.__dataclass_fields__))

    def restricted_to(self, rows: np.ndarray) -> Counterfactuals:
        """The windows among cache rows ``rows`` (a data module's split), with ``rows``
        renumbered to positions in ``rows``: what ``WindowBatches`` indexes by."""
        picked = self.among(rows)
        position = {int(r): i for i, r in enumerate(np.asarray(rows).tolist())}
        renumbered = np.array([position[int(r)] for r in picked.rows.tolist()], np.int64)
        return replace(picked, rows=renumbered)

    def interacting(self) -> np.ndarray:
        """``(W, S)`` agents whose positions under the stored plans lie more than
        ``INTERACTING_SPAN_M`` apart at some step where all of them are valid."""
        stored = self.plan_valid[:, :, None, None]
        everywhere = (self.future_valid | ~stored).all(axis=1) & self.future_valid.any(1)
        xy = np.where(stored[..., None], self.future, np.nan)  # (W, K, S, T, 2)
        gaps = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)  # (W, K, K, S, T)
        span = np.nan_to_num(np.nanmax(gaps, axis=(1, 2)))
        out = (np.where(everywhere, span, 0.0) > INTERACTING_SPAN_M).any(axis=-1)
        return np.asarray(out)


def load(path: Path, prep_out: Path, split: CacheSplit) -> Counterfactuals:
    """The counterfactuals of ``split``'s decision windows (those the file holds)."""
    try:
        table = pq.read_table(path)
    except (OSError, ValueError) as err:
        raise InputError(f"{path}: cannot read the counterfactuals ({err})") from err
    layout = split.layout
    slots = layout.arrays["agent_valid"].shape[0]
    row_of = {key: i for i, key in enumerate(split.keys())}
    windows = read_table(prep_out, "windows").select(["scenario_id", "window_index", "agent_id"])
    ids_of = {
        (sid, int(w)): np.asarray(ids, np.int64)
        for sid, w, ids in zip(
            windows.column("scenario_id").to_pylist(),
            windows.column("window_index").to_pylist(),
            windows.column("agent_id").to_pylist(),
            strict=True,
        )
    }
    sids = table.column("scenario_id").to_pylist()
    steps = table.column("step").to_numpy()
    groups: dict[tuple[str, int], list[int]] = {}
    for i, (sid, step) in enumerate(zip(sids, steps.tolist(), strict=True)):
        offset = step - (layout.history_steps - 1)
        if offset < 0 or offset % layout.window_stride:
            continue
        key = (sid, offset // layout.window_stride)
        if key in row_of:
            groups.setdefault(key, []).append(i)
    if not groups:
        return _empty(layout.future_steps, slots)
    k = max(len(g) for g in groups.values())
    w, s, t = len(groups), slots, layout.future_steps
    plan = np.zeros((w, k, t, 4), np.float32)
    plan_valid = np.zeros((w, k), bool)
    chosen = np.zeros((w, k), bool)
    future = np.zeros((w, k, s, t, 2), np.float32)
    future_valid = np.zeros((w, k, s, t), bool)
    plans = table.column("plan").to_pylist()
    agents = table.column("agent_id").to_pylist()
    futures = table.column("future_xy").to_pylist()
    valids = table.column("future_valid").to_pylist()
    is_chosen = table.column("chosen").to_pylist()
    rows = np.zeros(w, np.int64)
    for n, (key, members) in enumerate(sorted(groups.items(), key=lambda kv: row_of[kv[0]])):
        rows[n] = row_of[key]
        slot_of = {int(a): j for j, a in enumerate(ids_of[key].tolist()) if j > 0}
        for j, i in enumerate(members):
            plan[n, j] = plans[i]
            plan_valid[n, j], chosen[n, j] = True, is_chosen[i]
            cf_xy, cf_valid = np.asarray(futures[i]), np.asarray(valids[i], bool)
            for a, agent in enumerate(agents[i]):
                slot = slot_of.get(int(agent))
                if slot is not None:
                    future[n, j, slot], future_valid[n, j, slot] = cf_xy[a], cf_valid[a]
    return Counterfactuals(rows, plan, plan_valid, chosen, future, future_valid)


def _empty(t: int, s: int) -> Counterfactuals:
    return Counterfactuals(
        rows=np.zeros(0, np.int64),
        plan=np.zeros((0, 0, t, 4), np.float32),
        plan_valid=np.zeros((0, 0), bool),
        chosen=np.zeros((0, 0), bool),
        future=np.zeros((0, 0, s, t, 2), np.float32),
        future_valid=np.zeros((0, 0, s, t), bool),
    )


@dataclass(frozen=True)
class FollowerResponse:
    """For each follower of the AV at a decision window (an agent behind it in its lane,
    moving), how far it travels along the AV's heading within the horizon under the
    slowest and the fastest stored plan: as predicted (the most likely mode) and as the
    world rolled it out."""

    predicted_slow: np.ndarray
    predicted_fast: np.ndarray
    true_slow: np.ndarray
    true_fast: np.ndarray

    def __len__(self) -> int:
        return len(self.true_slow)


def followers(batch: dict[str, Any]) -> np.ndarray:
    """``(B, N)`` other agents valid now 3-40 m behind the AV within half a lane of its
    line, heading its way at more than 2 m/s."""
    now = np.asarray(batch["agent_history"][:, 1:, -1], np.float64)
    alive = np.asarray(batch["agent_history_valid"][:, 1:, -1], bool)
    x, y, heading = now[..., 0], now[..., 1], now[..., 2]
    speed = np.hypot(now[..., 3], now[..., 4])
    out: np.ndarray = (
        alive & (x < -3) & (x > -40) & (np.abs(y) < 1.75) & (np.cos(heading) > 0.9) & (speed > 2)
    )
    return out


def follower_response(
    predict: Callable[[dict[str, Any], np.ndarray], np.ndarray],
    windows: Callable[[np.ndarray], dict[str, Any]],
    cf: Counterfactuals,
    min_speed_gap: float = 3.0,
) -> FollowerResponse:
    """``predict(batch, plan)`` gives ``(B, N, T, 2)`` predicted displacements of the other
    agents under ``plan`` ``(B, T, 4)``; ``windows(rows)`` the batch of cf's rows. Windows
    whose slowest and fastest stored plans end less than ``min_speed_gap`` m/s apart are
    left out."""
    final_speed = np.where(cf.plan_valid, cf.plan[:, :, -1, 3], np.nan)
    spread = (
        np.nan_to_num(np.nanmax(final_speed, 1) - np.nanmin(final_speed, 1))
        if len(cf)
        else np.zeros(0)
    )
    usable = np.flatnonzero(spread >= min_speed_gap)
    parts: dict[str, list[np.ndarray]] = {k: [] for k in FollowerResponse.__dataclass_fields__}
    for start in range(0, len(usable), 32):
        chunk = usable[start : start + 32]
        batch = windows(cf.rows[chunk])
        current_x = np.asarray(batch["agent_history"][:, 1:, -1, 0], np.float64)
        plans = {
            "slow": np.nanargmin(final_speed[chunk], axis=1),
            "fast": np.nanargmax(final_speed[chunk], axis=1),
        }
        known = followers(batch)  # a follower counts where both of its futures are known
        for k in plans.values():
            known &= cf.future_valid[chunk, k, 1:, -1]
        for name, k in plans.items():
            predicted = predict(batch, cf.plan[chunk, k])[..., -1, 0]  # (B, N) along the AV's x
            truth = cf.future[chunk, k, 1:, -1, 0] - current_x
            parts[f"predicted_{name}"].append(predicted[known])
            parts[f"true_{name}"].append(truth[known])
    return FollowerResponse(
        **{k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    )
