"""The synthetic world's folder: its file names, tables and format version.

- ``synthetic.tfrecord-SSSSS-of-NNNNN``: Scenario protos, each shard written under a
  temporary name and renamed when complete;
- ``av_decisions.parquet``: every AV decision: the features of all proposals, which one was
  drawn and its probability (ground truth for cost learning), and how much the observed
  agents' futures depend on the proposal;
- ``counterfactuals.parquet``: at each decision window, the observed agents' futures under
  the chosen and ``counterfactuals`` other proposals, in the window's AV frame, agents by
  track id (ground truth for prediction under plans the AV did not take);
- ``world.json``: settings, seed, format version, planted weights, shards; written last.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from womd_tools.behaviour.features import feature_names
from womd_tools.errors import ConfigError, InputError
from womd_tools.io.atomic import write_bytes_atomically
from womd_tools.synth.config import WorldConfig
from womd_tools.timing import steps
from womd_tools.windows.extract import WindowConfig

# 2: the AV decides at the windows' current steps from what the cache holds (observation
# model), commits for replan_s (5 s), rear collisions are the follower's.
# 3: decisions carry reaction statistics; counterfactuals.parquet.
# 4: lanes the world lets nobody leave are parted by solid lines; 5: the step compiled (its
# powers round as libm's, not numpy's: the same rules, other bytes); 6: the cost counts every
# agent, followers too (other features where a follower meets a proposal, other draws), and
# decisions carry the features against the logged futures and a reference rollout (the
# reaction headroom); drivers may differ (rules.driver_spread, rules.closing_share) and a
# slow leader may block the AV's lane (traffic.slow_leader_share), all off by default
FORMAT_VERSION = 6
WORLD_FILE = "world.json"
DECISIONS_FILE = "av_decisions.parquet"
COUNTERFACTUALS_FILE = "counterfactuals.parquet"


def scenario_id(seed: int, index: int) -> str:
    """16 hex digits, like WOMD's ids, fixed by seed and index."""
    return hashlib.sha256(f"womd-synth/{seed}/{index}".encode()).hexdigest()[:16]


def decisions_table(rows: list[dict[str, Any]]) -> pa.Table:
    schema = pa.schema(
        [
            ("scenario_id", pa.string()),
            ("layout", pa.string()),
            ("step", pa.int16()),
            ("choice", pa.int16()),
            ("target_speed", pa.float32()),
            ("lateral", pa.int8()),
            ("probability", pa.float32()),
            ("features", pa.list_(pa.list_(pa.float32(), len(feature_names())))),
            # The same against the rollout under the chosen proposal for every proposal
            # (the logged futures, non-reactive): the reaction headroom's other side.
            ("features_logged", pa.list_(pa.list_(pa.float32(), len(feature_names())))),
            # And against the rollout under the proposal that carries on (keep the lane at
            # the target speed nearest the AV's speed): as if nobody reacted to a change.
            ("reference", pa.int16()),
            ("features_reference", pa.list_(pa.list_(pa.float32(), len(feature_names())))),
            ("valid", pa.list_(pa.bool_())),
            # Per observed agent valid at the horizon under every valid proposal: its type,
            # the P-weighted mean residual against constant velocity there, the P-weighted
            # variance of that residual over the proposals, and the span of its positions
            # (womd_tools.synth.interaction).
            ("reaction_kind", pa.list_(pa.int8())),
            ("reaction_residual", pa.list_(pa.list_(pa.float32(), 2))),
            ("reaction_variance", pa.list_(pa.float32())),
            ("reaction_span", pa.list_(pa.float32())),
            # The same over the valid proposals taken alike (the planner's candidates).
            ("reaction_residual_any", pa.list_(pa.list_(pa.float32(), 2))),
            ("reaction_variance_any", pa.list_(pa.float32())),
        ],
        metadata={"feature_names": json.dumps(feature_names())},
    )
    return pa.Table.from_pylist(rows, schema=schema)


def counterfactuals_table(rows: list[dict[str, Any]], steps: int) -> pa.Table:
    """One row per (decision window, proposal): the plan (x, y, heading, speed) and the
    observed agents' futures (x, y) under it, all in the window's AV frame."""
    schema = pa.schema(
        [
            ("scenario_id", pa.string()),
            ("step", pa.int16()),
            ("proposal", pa.int16()),
            ("chosen", pa.bool_()),
            ("plan", pa.list_(pa.list_(pa.float32(), 4), steps)),
            ("agent_id", pa.list_(pa.int64())),
            ("future_xy", pa.list_(pa.list_(pa.list_(pa.float32(), 2), steps))),
            ("future_valid", pa.list_(pa.list_(pa.bool_(), steps))),
        ]
    )
    return pa.Table.from_pylist(rows, schema=schema)


def write_world_tables(
    out: Path, decisions: list[dict[str, Any]], counterfactuals: list[dict[str, Any]], steps: int
) -> None:
    """``av_decisions.parquet`` and ``counterfactuals.parquet`` from the shards' rows."""
    for name, table in (
        (DECISIONS_FILE, decisions_table(decisions)),
        (COUNTERFACTUALS_FILE, counterfactuals_table(counterfactuals, steps)),
    ):
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink, compression="zstd")
        write_bytes_atomically(out / name, sink.getvalue().to_pybytes())


def world_document(
    world: WorldConfig, description: dict[str, Any], shards: list[tuple[str, int]]
) -> dict[str, Any]:
    """``world.json``: what made the world (``description``) and its shards (name, count)."""
    return {
        "format_version": FORMAT_VERSION,
        "generator": "womd_tools.synth",
        "settings": description,
        "planted_weights": dict(world.weights),
        "feature_names": list(feature_names()),
        "choice_rule": "P(proposal) = exp(-w.f / temperature) / Z over valid proposals",
        "observation": (
            "at each decision the AV sees what the cache's window at that step holds: the "
            "observation.num_agents nearest agents valid now within "
            "observation.max_distance_m (reactive rollouts of them, pedestrians too, under "
            "each proposal), the signals now held over the horizon, and a "
            "red or amber stop line on its route as a stopped obstacle. Every agent enters "
            "the cost, followers too (in its rollouts they brake for it)"
        ),
        "shards": [{"file": name, "scenarios": count} for name, count in shards],
        "num_steps": world.num_steps,
        "current_index": world.current_index,
    }


# The window contract's settings a world is made for, as WorldConfig.made_for sets them.
CONTRACT = ("history_steps", "future_steps", "stride", "num_agents", "max_distance_m")


def window_contract(world: dict[str, Any]) -> dict[str, float]:
    """The windows a world was made for, read back from its recorded settings
    (``world.json``'s ``settings.world``; :meth:`WorldConfig.made_for` wrote them)."""
    return {
        "history_steps": int(world["first_decision_step"]) + 1,
        "future_steps": steps(float(world["proposals"]["horizon_s"])),
        "stride": steps(float(world["safety_check_s"])),
        "num_agents": int(world["observation"]["num_agents"]),
        "max_distance_m": float(world["observation"]["max_distance_m"]),
    }


def check_agrees(world_folder: Path, windows: WindowConfig, where: str) -> None:
    """Refuses, in one line, windows of a world made for other windows: its AV decided on
    their grid from what they hold (:meth:`WorldConfig.made_for`), so windows cut with
    another stride, history, future, slot count or distance would be labelled with
    decisions it did not take from what they hold. No ``world.json``: not a world."""
    path = world_folder / WORLD_FILE
    if not path.is_file():
        return
    try:
        made_for = window_contract(json.loads(path.read_text())["settings"]["world"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise InputError(f"{path}: not a womd-prep synth world.json ({err})") from err
    these = {name: getattr(windows, name) for name in CONTRACT}
    if differ := [name for name in CONTRACT if float(made_for[name]) != float(these[name])]:
        theirs = " ".join(f"windows.{n}={made_for[n]:g}" for n in differ)
        ours = " ".join(f"windows.{n}={these[n]:g}" for n in differ)
        raise ConfigError(
            f"{where}: the world {world_folder} was made for {theirs}, these windows have "
            f"{ours}; cut them with the world's (or make the world with these)"
        )
