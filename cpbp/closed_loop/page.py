"""The closed-loop report's runs and page: every driver from every start
(:func:`drive_start`, one start a task of the jobs' executor), the table (means with 95 %
intervals, scenarios resampled) and the GIFs (:mod:`cpbp.closed_loop.report` says what it
holds)."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cpbp.closed_loop.logs import replay
from cpbp.closed_loop.metrics import replay_metrics, synthetic_metrics
from cpbp.closed_loop.synthetic import run_synthetic
from womd_tools.cache.window import WindowSettings
from womd_tools.errors import InputError
from womd_tools.jobs.executors import Executor
from womd_tools.scenario.reader import read_scenarios
from womd_tools.scenario.types import Scenario
from womd_tools.stats import bootstrap_interval
from womd_tools.synth.world import WorldConfig

if TYPE_CHECKING:
    from cpbp.closed_loop.report import Settings

REFERENCE = "planted driver"
LOG = "log"
AGENTS_SAID = {"log": "replayed from the log", "idm": "driven by IDM along their logged paths"}


@dataclass(frozen=True)
class Start:
    """One start every driver drives from: a synthetic scenario ``(layout, index, step)``
    or a logged one ``(source path, record, scenario id, step)``."""

    number: int
    settings: Settings
    window: WindowSettings
    drivers: dict[str, Any]  # the reference first
    scene: tuple[Any, ...]
    drawn: bool  # its runs are kept for the GIF


Metrics = dict[str, dict[str, dict[str, float]]]  # table -> driver -> metric -> value


def drive_start(start: Start) -> tuple[int, Metrics, dict[str, Any] | None]:
    """Every driver from one start, and each run's metrics against the reference's: one
    table of the synthetic world, or one per way the logged scene's agents drive."""
    s, window = start.settings, start.window
    runs: dict[str, Any]
    if s.world == "synthetic":
        layout, index, step = start.scene
        where = {"layout": layout, "index": index, "seed": s.seed, "start_step": step}
        runs = {
            name: run_synthetic(
                driver, **where, settings=window, world=s.world_settings, loop=s.loop
            )
            for name, driver in start.drivers.items()
        }
        tables = {"": {name: synthetic_metrics(run, runs[REFERENCE]) for name, run in runs.items()}}
        return start.number, tables, (runs if start.drawn else None)
    path, record, scenario_id, step = start.scene
    scenario = _scenario(path, record, scenario_id)
    tables, drawn = {}, None
    for agents in s.agents:
        runs = {
            name: replay(scenario, step, driver, window, s.loop, agents)
            for name, driver in start.drivers.items()
        }
        tables[agents] = {name: replay_metrics(run, runs[LOG]) for name, run in runs.items()}
        drawn = drawn or (runs if start.drawn else None)  # the first agents' runs drawn
    return start.number, tables, drawn


def page(s: Settings, starts: list[Start], out: Path, root: str) -> list[str]:
    """Every start driven (on ``report.workers`` processes), the table of each driver's
    metrics over them, and the GIFs of the starts drawn."""
    synthetic = s.world == "synthetic"
    reference = REFERENCE if synthetic else LOG
    started = time.perf_counter()
    executor = Executor(kind="process", workers=s.workers)
    results: list[Any] = [None] * len(starts)
    for done, (number, metrics, runs) in enumerate(executor.run(drive_start, starts), 1):
        results[number] = (metrics, runs)
        print(f"closed loop{'' if synthetic else ' on logs'}: {done} of {len(starts)} starts")
    seconds = time.perf_counter() - started
    per_table: dict[str, dict[str, list[dict[str, float]]]] = {}
    pictures = []
    for start, (tables, runs) in zip(starts, results, strict=True):
        for table, metrics in tables.items():
            for name, values in metrics.items():
                per_table.setdefault(table, {}).setdefault(name, []).append(values)
        if runs is not None:
            gif = f"closed_loop_{start.scene[0]}.gif" if synthetic else "closed_loop_logs.gif"
            pictures.append(_picture(out, gif, runs, reference))
    if synthetic:
        scenarios = np.array(
            [f"{layout}/{index}" for layout, index, _ in (x.scene for x in starts)]
        )
        changed = _changed(s.world_settings, WorldConfig())
        world = f"; world settings {changed}" if changed else ""
        head = [
            "# Closed loop in the reactive synthetic world",
            "",
            f"{len(starts)} starts (seed {s.seed}; layouts {', '.join(s.layouts)}; "
            f"{s.scenarios} scenarios each; start steps {list(s.start_steps)}{world}), "
            f"{s.duration_s} s driven per run, a decision every {s.replan_s} s; "
            f"{seconds:.0f} s on {s.workers} processes. Means with 95 % intervals (scenarios "
            "resampled); ADE/FDE, KL and cost gap are against the planted driver's run from "
            "the same start (see cpbp/closed_loop/metrics.py for every definition).",
        ]
    else:
        scenarios = np.array([x.scene[2] for x in starts])
        head = [
            "# Closed loop on logged scenes",
            "",
            f"{len(starts)} starts: the windows of split {s.split} of {root} "
            f"({len(set(scenarios.tolist()))} scenarios), a table for each way the other "
            f"agents drive; up to {s.duration_s} s driven per run (cut where the log ends), "
            f"a decision every {s.replan_s} s; {seconds:.0f} s on {s.workers} processes. "
            "Means with 95 % intervals (scenarios resampled); ADE/FDE and progress against "
            "the logged AV. Collisions at fault, the drivable area and the time to "
            "collision are judged as nuPlan does (cpbp/closed_loop/fault.py; every "
            "definition in cpbp/closed_loop/metrics.py).",
        ]
    shown = SHOWN if synthetic else SHOWN_LOGS
    body = []
    for table, per_driver in per_table.items():
        if table:
            body += [f"**The other agents {AGENTS_SAID[table]}** (`report.agents`: {table})", ""]
        body += [_table(per_driver, scenarios, shown), ""]
    return [*head, "", *body, *[f"![{p}]({p})" for p in pictures]]


def _picture(out: Path, name: str, runs: dict[str, Any], reference: str) -> str:
    from cpbp.closed_loop.animation import animate

    # the planner with the learned cost and the oracle, or the first row report.drivers kept
    others = [n for n in runs if n != reference]
    other = "oracle + learned cost" if "oracle + learned cost" in runs else others[0]
    animate(runs[reference], runs[other], out / name, (f"{reference} (reference)", other))
    return name


SHOWN = {
    "collision": ("collision rate", "{:.2f}"),
    "off_route": ("off route", "{:.2f}"),
    "progress_m": ("progress (m)", "{:.1f}"),
    "stalled": ("stalled", "{:.2f}"),
    "max_accel": ("max abs a (m/s2)", "{:.2f}"),
    "max_jerk": ("max abs jerk (m/s3)", "{:.2f}"),
    "min_headway_s": ("min headway (s)", "{:.2f}"),
    "red_crossings": ("red/amber crossings", "{:.2f}"),
    "ade_5s": ("ADE 5 s (m)", "{:.2f}"),
    "fde_run": ("FDE run (m)", "{:.2f}"),
    "kl": ("KL from planted", "{:.2f}"),
    "cost_gap": ("planted-cost gap", "{:.2f}"),
}
SHOWN_LOGS = {
    "at_fault": ("at-fault collision", "{:.2f}"),
    "overlap": ("any overlap", "{:.2f}"),
    "rear_ended": ("rear-ended", "{:.2f}"),
    "off_drivable": ("off drivable area", "{:.2f}"),
    "edge_crossings": ("road edges crossed", "{:.2f}"),
    "ttc_short": ("TTC < 0.95 s", "{:.2f}"),
    "progress_m": ("progress (m)", "{:.1f}"),
    "progress_ratio": ("progress / log's", "{:.2f}"),
    "stalled": ("stalled", "{:.2f}"),
    "red_crossings": ("reds passed", "{:.2f}"),
    "amber_crossings": ("ambers passed", "{:.2f}"),
    "max_accel": ("max abs a (m/s2)", "{:.2f}"),
    "max_jerk": ("max abs jerk (m/s3)", "{:.2f}"),
    "ade_5s": ("ADE 5 s (m)", "{:.2f}"),
    "fde_run": ("FDE run (m)", "{:.2f}"),
}


def _table(
    per_driver: dict[str, list[dict[str, float]]],
    scenarios: np.ndarray,
    shown: dict[str, tuple[str, str]],
) -> str:
    header = "| driver | " + " | ".join(title for title, _ in shown.values()) + " |"
    rows = [header, "|---|" + "---:|" * len(shown)]
    for name, runs in per_driver.items():
        cells = []
        for key, (_, form) in shown.items():
            values = np.array([m[key] for m in runs])
            if key == "min_headway_s":
                values = np.minimum(values, 10.0)  # none ahead: capped at 10 s
            ok = np.isfinite(values)  # a metric a run could not give is left out
            if not ok.any():
                cells.append("n/a")
                continue
            low, high = bootstrap_interval(values[ok], scenarios[ok], draws=2000)
            mean = float(values[ok].mean())
            cells.append(f"{form.format(mean)} [{form.format(low)}, {form.format(high)}]")
        rows.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _changed(settings: Any, default: Any) -> dict[str, Any]:
    """The settings (a dataclass, its groups recursively) that differ from ``default``."""
    out: dict[str, Any] = {}
    for name in settings.__dataclass_fields__:
        value, was = getattr(settings, name), getattr(default, name)
        if hasattr(value, "__dataclass_fields__"):
            if inner := _changed(value, was):
                out[name] = inner
        elif value != was:
            out[name] = value
    return out


def _scenario(path: str, index: int, scenario_id: str) -> Scenario:
    for record in read_scenarios(path):
        if record.record_index == index:
            if record.scenario is None or record.scenario.scenario_id != scenario_id:
                raise InputError(f"{path}: record {index} is not scenario {scenario_id}")
            return record.scenario
    raise InputError(f"{path}: no record {index}; the windows table is older than its source")
