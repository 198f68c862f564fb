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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from womd_tools.behaviour.features import feature_names
from womd_tools.io import TFRecordWriter
from womd_tools.io.atomic import remove_path, temporary_name, write_bytes_atomically
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.world import WorldConfig, simulate

# 2: the AV decides at the windows' current steps from what the cache holds (observation
# model), commits for replan_s (5 s), rear collisions are the follower's.
# 3: decisions carry reaction statistics; counterfactuals.parquet.
FORMAT_VERSION = 3
WORLD_FILE = "world.json"
DECISIONS_FILE = "av_decisions.parquet"
COUNTERFACTUALS_FILE = "counterfactuals.parquet"


def scenario_id(seed: int, index: int) -> str:
    """16 hex digits, like WOMD's ids, fixed by seed and index."""
    return hashlib.sha256(f"womd-synth/{seed}/{index}".encode()).hexdigest()[:16]


@dataclass(frozen=True)
class ShardJob:
    path: Path
    indices: tuple[int, ...]
    seed: int
    world: WorldConfig


ShardRows = tuple[list[dict[str, Any]], list[dict[str, Any]]]


def write_shard(job: ShardJob) -> tuple[Path, ShardRows]:
    """Simulates the shard's scenarios and writes them; returns the shard's AV decisions
    and counterfactual rows."""
    rows, counterfactual_rows = [], []
    tmp = temporary_name(job.path)
    try:
        with TFRecordWriter(tmp) as writer:
            for index in job.indices:
                layout = job.world.layouts[index % len(job.world.layouts)]
                sid = scenario_id(job.seed, index)
                recording = simulate(index, sid, layout, job.seed, job.world)
                frame_rng = np.random.default_rng([job.seed, index, 1])
                message = scenario_message(recording, frame_rng)
                writer.write(message.SerializeToString())
                for decision in recording.decisions:
                    rows.append({"scenario_id": sid, "layout": layout, **decision})
                track_ids = np.array([track.id for track in message.tracks], np.int64)
                for cf in recording.counterfactuals:
                    for k, proposal in enumerate(cf.proposals.tolist()):
                        counterfactual_rows.append(
                            {
                                "scenario_id": sid,
                                "step": cf.step,
                                "proposal": proposal,
                                "chosen": k == 0,
                                "plan": cf.plan[k].astype(np.float32).tolist(),
                                "agent_id": track_ids[cf.agents].tolist(),
                                "future_xy": cf.xy[k].astype(np.float32).tolist(),
                                "future_valid": cf.valid[k].tolist(),
                            }
                        )
        tmp.rename(job.path)
    finally:
        remove_path(tmp)  # a failed or interrupted shard leaves nothing behind
    return job.path, (rows, counterfactual_rows)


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
            "red or amber stop line on its route as a stopped obstacle. An agent that starts "
            "behind it is a follower (no safety, headway or lateral-distance cost), nor is a "
            "collision from behind in its lane charged"
        ),
        "shards": [{"file": name, "scenarios": count} for name, count in shards],
        "num_steps": world.num_steps,
        "current_index": world.current_index,
    }
