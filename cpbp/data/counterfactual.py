"""Counterfactual ground truth: the other agents' futures under AV plans that were not taken.

A synthetic world stores, at each decision window, the observed agents' futures under the
chosen proposal and a few others (``counterfactuals.parquet``, AV frame of the window, agents
by track id; see :mod:`womd_tools.synth.files`). Here they are joined to a cache split's
rows (by scenario and window, the window's current step being the decision step) and slots
(by the windows table's ``agent_id``), so that a network can be scored under plans the AV did
not take, as planning uses it.

An agent *interacts* in a window when its stored futures end more than
``INTERACTING_SPAN_M`` apart across the stored plans (:mod:`womd_tools.behaviour.reaction`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from womd_tools.behaviour.reaction import INTERACTING_SPAN_M
from womd_tools.cache.store import CacheSplit
from womd_tools.errors import InputError
from womd_tools.tables.content import read_table


@dataclass(frozen=True)
class Counterfactuals:
    """``W`` decision windows of a split with ``K`` stored plans each (the chosen first)."""

    rows: np.ndarray  # (W,) the windows' rows in the cache split
    plan: np.ndarray  # (W, K, T, 4) x, y, heading, speed in the AV frame
    plan_valid: np.ndarray  # (W, K) False where fewer plans were stored
    chosen: np.ndarray  # (W, K) the plan the AV took
    proposal: np.ndarray  # (W, K) each plan's index on the proposal grid (-1: none stored)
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
        if self.future.size == 0:  # no windows (a small split), or no agents in them
            return np.zeros(self.future.shape[0:1] + self.future.shape[2:3], bool)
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
    layout.check_world(path.parent)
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
    proposal = np.full((w, k), -1, np.int64)
    future = np.zeros((w, k, s, t, 2), np.float32)
    future_valid = np.zeros((w, k, s, t), bool)
    plans = table.column("plan").to_pylist()
    agents = table.column("agent_id").to_pylist()
    futures = table.column("future_xy").to_pylist()
    valids = table.column("future_valid").to_pylist()
    is_chosen = table.column("chosen").to_pylist()
    grid = table.column("proposal").to_pylist()
    rows = np.zeros(w, np.int64)
    for n, (key, members) in enumerate(sorted(groups.items(), key=lambda kv: row_of[kv[0]])):
        rows[n] = row_of[key]
        slot_of = {int(a): j for j, a in enumerate(ids_of[key].tolist()) if j > 0}
        for j, i in enumerate(members):
            plan[n, j] = plans[i]
            plan_valid[n, j], chosen[n, j], proposal[n, j] = True, is_chosen[i], grid[i]
            cf_xy, cf_valid = np.asarray(futures[i]), np.asarray(valids[i], bool)
            for a, agent in enumerate(agents[i]):
                slot = slot_of.get(int(agent))
                if slot is not None:
                    future[n, j, slot], future_valid[n, j, slot] = cf_xy[a], cf_valid[a]
    return Counterfactuals(rows, plan, plan_valid, chosen, proposal, future, future_valid)


def _empty(t: int, s: int) -> Counterfactuals:
    return Counterfactuals(
        rows=np.zeros(0, np.int64),
        plan=np.zeros((0, 0, t, 4), np.float32),
        plan_valid=np.zeros((0, 0), bool),
        chosen=np.zeros((0, 0), bool),
        proposal=np.zeros((0, 0), np.int64),
        future=np.zeros((0, 0, s, t, 2), np.float32),
        future_valid=np.zeros((0, 0, s, t), bool),
    )
