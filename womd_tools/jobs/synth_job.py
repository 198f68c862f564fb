"""``womd-prep synth``: a synthetic world (its folder's format: :mod:`womd_tools.synth.files`)
made shard by shard on the executor's pool, under ``out``'s lock.

The same settings and seed give the same bytes. ``world.json`` is written last: a rerun with
the same settings finds it and does nothing; other settings on the same ``out`` are refused
unless ``force=true``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from womd_tools.behaviour.features import planted_weights
from womd_tools.configs import Range, check_ranges, compose_raw, declared_ranges, typed, within
from womd_tools.errors import ConfigError, InputError
from womd_tools.io import TFRecordWriter
from womd_tools.io.atomic import (
    remove_path,
    remove_temporaries,
    temporary_name,
    write_bytes_atomically,
)
from womd_tools.jobs.executors import Executor, executor_from
from womd_tools.jobs.lock import OutputLock
from womd_tools.jobs.memory import Estimate, world_estimate
from womd_tools.synth.config import MADE_FOR, refuse_made_for
from womd_tools.synth.files import (
    FORMAT_VERSION,
    WORLD_FILE,
    scenario_id,
    world_document,
    write_world_tables,
)
from womd_tools.synth.proto import scenario_message
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate
from womd_tools.windows.extract import WindowConfig


@dataclass(frozen=True)
class SynthSettings:
    out: Path
    num_scenarios: int
    seed: int
    scenarios_per_shard: int
    world: WorldConfig
    force: bool
    progress: bool
    pool: Executor  # where shard tasks run (conf/executor/*.yaml), validated once

    @property
    def num_shards(self) -> int:
        return -(-self.num_scenarios // self.scenarios_per_shard)

    def description(self) -> dict[str, Any]:
        """What the bytes depend on (not where or how fast they are made)."""
        return {
            "num_scenarios": self.num_scenarios,
            "seed": self.seed,
            "scenarios_per_shard": self.scenarios_per_shard,
            "world": asdict(self.world),
        }


def compose_synth(overrides: list[str], windows: WindowConfig | None = None) -> SynthSettings:
    """The settings of ``womd-prep synth`` with ``overrides``; the world is made for
    ``windows`` (a job's prep windows) or, not given, for the composed ``windows`` group."""
    for override in overrides:
        refuse_made_for(override.split("=", 1)[0].lstrip("+~"), "")
    if windows is not None and (given := [o for o in overrides if o.startswith("windows.")]):
        raise ConfigError(
            f"{given[0]}: this world is made for the job's windows; set them in the job's "
            "overrides (or on the command line)"
        )
    raw = compose_raw("synth", overrides)
    layouts = raw["layouts"]
    if not isinstance(layouts, list) or not layouts or set(map(str, layouts)) - set(LAYOUTS):
        raise ConfigError(f"layouts must be a non-empty list of {LAYOUTS}, got {layouts}")
    top = typed(_SynthScalars, {k: raw[k] for k in _SYNTH_SCALARS}, "")
    traffic = raw["traffic"]
    if not isinstance(traffic, dict) or (unknown := set(traffic) - _TRAFFIC_KEYS):
        raise ConfigError(f"traffic: unknown settings {sorted(unknown or [traffic])}")
    # The world's own settings: the top-level ones and the traffic group, checked by type
    # (with the traffic group's names in messages), then by WorldConfig's own checks.
    world_raw = {k: raw[k] for k in _WORLD_KEYS} | dict(traffic)
    if isinstance(world_raw["weights"], dict):  # the registry's planted cost, some overridden
        world_raw["weights"] = planted_weights() | world_raw["weights"]
    try:
        world = typed(WorldConfig, world_raw, "", layouts=tuple(str(x) for x in layouts))
    except ConfigError as err:  # the traffic group's settings by their full names
        name = str(err).split(" ", 1)[0].rstrip(":")
        raise ConfigError(f"traffic.{err}" if name in _TRAFFIC_KEYS else str(err)) from None
    try:
        world = world.made_for(windows or WindowConfig.of(raw["windows"]))
    except ValueError as err:  # a rule between the windows and the world's own settings
        raise ConfigError(str(err)) from None
    settings = SynthSettings(
        out=Path(str(raw["out"])),
        num_scenarios=top.num_scenarios,
        seed=top.seed,
        scenarios_per_shard=top.scenarios_per_shard,
        world=world,
        force=top.force,
        progress=top.progress,
        pool=executor_from(raw["executor"]),
    )
    world_memory(settings).check(top.memory_budget_gb)
    return settings


def world_memory(settings: SynthSettings) -> Estimate:
    world = settings.world
    return world_estimate(
        num_scenarios=settings.num_scenarios,
        num_steps=world.num_steps,
        first_decision_step=world.first_decision_step,
        replan_s=world.replan_s,
        counterfactuals=world.counterfactuals,
        num_agents=world.observation.num_agents,
        horizon_steps=world.proposals.num_steps,
    )


@dataclass(frozen=True, slots=True)
class _SynthScalars:
    """The settings of ``conf/synth.yaml`` about the job, not the world, checked strictly."""

    num_scenarios: int = within(1, 10_000_000)
    seed: int = within(0, 2**32 - 1)  # numpy's seeds are non-negative
    scenarios_per_shard: int = within(1, 100_000)
    force: bool = False
    progress: bool = True
    memory_budget_gb: float | None = within(0, 100_000, default=None, low_open=True)

    def __post_init__(self) -> None:
        check_ranges(self)


_SYNTH_SCALARS = tuple(f.name for f in fields(_SynthScalars))
_WORLD_KEYS = (
    "duration_s",
    "replan_s",
    "weights",
    "temperature",
    "counterfactuals",
    "proposals",
    "rules",
)
# The traffic group of conf/synth.yaml: WorldConfig's other fields.
_TRAFFIC_KEYS = frozenset(f.name for f in fields(WorldConfig)) - {
    *_WORLD_KEYS,
    "layouts",
    "first_decision_step",
    "safety_check_s",
    "observation",
}


def setting_ranges() -> dict[str, Range]:
    """The declared range of every numeric setting of ``conf/synth.yaml``, by dotted key
    (the world's traffic settings under ``traffic.``)."""
    world = {
        (f"traffic.{key}" if key in _TRAFFIC_KEYS else key): allowed
        for key, allowed in declared_ranges(WorldConfig).items()
        if key not in MADE_FOR
    }
    return (
        declared_ranges(_SynthScalars)
        | world
        | declared_ranges(WindowConfig, "windows.")
        | declared_ranges(Executor, "executor.")
    )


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


def run_synth(settings: SynthSettings) -> Path:
    """Writes the world (or finds it made already), holding ``out``'s lock meanwhile; a
    killed run's temporaries are removed first, so no later job mistakes them for shards."""
    with OutputLock(settings.out):
        remove_temporaries([], shallow=[settings.out])
        return _write_world(settings)


def _write_world(settings: SynthSettings) -> Path:
    out = settings.out
    world_file = out / WORLD_FILE
    description = settings.description()
    if world_file.exists() and not settings.force:
        previous = json.loads(world_file.read_text())
        same = previous.get("settings") == json.loads(json.dumps(description))
        if same and previous.get("format_version") == FORMAT_VERSION:
            return world_file
        if same:  # derived data of an older world format: made again, as a cache would be
            print(
                f"{out}: a world of format {previous.get('format_version')}, this code "
                f"writes {FORMAT_VERSION}; making it again",
                file=sys.stderr,
            )
        else:
            raise InputError(
                f"{out}: holds a synthetic world made with other settings; use another out= "
                "or force=true to replace it"
            )
    world_file.unlink(missing_ok=True)
    n = settings.num_shards
    jobs = [
        ShardJob(
            out / f"synthetic.tfrecord-{k:05d}-of-{n:05d}",
            tuple(
                range(
                    k * settings.scenarios_per_shard,
                    min((k + 1) * settings.scenarios_per_shard, settings.num_scenarios),
                )
            ),
            settings.seed,
            settings.world,
        )
        for k in range(n)
    ]
    for stale in out.glob("synthetic.tfrecord-*"):
        if stale not in {j.path for j in jobs}:
            stale.unlink()
    results: dict[Path, ShardRows] = {}
    bar = tqdm(total=n, desc="synth", unit="shard", disable=not settings.progress, file=sys.stderr)
    with bar:
        for path, rows in settings.pool.run(write_shard, jobs):
            results[path] = rows
            bar.update(1)
    # Process pools finish in any order; the tables follow shard order.
    decisions = [row for job in jobs for row in results[job.path][0]]
    counterfactuals = [row for job in jobs for row in results[job.path][1]]
    write_world_tables(out, decisions, counterfactuals, settings.world.proposals.num_steps)
    world = world_document(
        settings.world, description, [(j.path.name, len(j.indices)) for j in jobs]
    )
    write_bytes_atomically(world_file, json.dumps(world, indent=1).encode())
    return world_file
