"""``python evaluate.py report=closed_loop``: drivers from the same starts, in the reactive
synthetic world (``report.world=synthetic``) or on the logged scenes of a prepared folder
(``report.world=logs``, the windows of ``data``'s ``report.split``); the metrics as means
with 95 % intervals (scenarios resampled) and a GIF of the first start beside the
reference. Writes ``<out>/closed_loop.md`` (``closed_loop_logs.md``) and the GIFs.

Every window driver builds its windows with the settings of ``data``'s cache (its
``layout.json``): the cache the learned cost and the networks were trained on.

Drivers, in both worlds (:mod:`cpbp.closed_loop.roster`): the planner with the learned cost
(``report.weights``) and the oracle (the world's rollouts, or the logged futures), CTRV, or
the CMP checkpoints of ``report.networks`` (a conditional and a non-conditional one) as
predictions; every ranker of ``report.rankers`` with the oracle, fitted on the IRL windows of
``report.fit_data``'s cache with the logged futures (as ``report=planning`` fits them); and a
driver that always brakes. The synthetic world adds its planted driver (the reference) and
the planner with the planted cost; log replay has the log as its reference.
``report.drivers`` runs only the drivers it names (the reference always runs): rows added to
a table made before, from the same starts. The starts run on the jobs' process executor
(``report.workers`` processes).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
from omegaconf import DictConfig, OmegaConf

from cpbp.closed_loop.drivers import Oracle, PlannerDriver
from cpbp.closed_loop.logs import replay
from cpbp.closed_loop.loop import LoopConfig
from cpbp.closed_loop.metrics import replay_metrics, synthetic_metrics
from cpbp.closed_loop.roster import chosen, fit_data, fitted_rankers, window_drivers
from cpbp.closed_loop.synthetic import PlantedDriver, run_synthetic
from cpbp.settings import check_common, settings_of
from cpbp.tasks import ensure_cache
from womd_tools.cache.store import Layout
from womd_tools.cache.window import WindowSettings
from womd_tools.configs import check_ranges, typed, within
from womd_tools.errors import ConfigError, InputError
from womd_tools.jobs.executors import Executor
from womd_tools.scenario.reader import read_scenarios
from womd_tools.scenario.types import Scenario
from womd_tools.stats import bootstrap_interval
from womd_tools.synth.world import WorldConfig
from womd_tools.tables.content import read_table

REFERENCE = "planted driver"
LOG = "log"
AGENTS_SAID = {"log": "replayed from the log", "idm": "driven by IDM along their logged paths"}
WORLDS = ("synthetic", "logs")
# The planted cost scoring every proposal against the world's rollout under the one that
# carries on: what the reaction is worth when driving.
NOBODY_REACTS = "non-reactive oracle + planted cost"
RANKERS = ("maxent", "maxmargin", "manual", "idm_mobil", "nn_classifier", "nn_regressor")


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=closed_loop``'s settings (conf/report/closed_loop.yaml)."""

    world: str = "synthetic"
    weights: str | None = None
    networks: dict[str, str | None] = field(default_factory=dict)
    drivers: tuple[str, ...] | None = None
    rankers: tuple[str, ...] = RANKERS
    fit_data: Any = None  # a conf/data option's name, or a data group (given as it is)
    fit_windows: int = within(1, 1_000_000, default=400)
    duration_s: float = within(0, 60, default=8.0, low_open=True)
    replan_s: float = within(0.1, 20, default=1.0)
    workers: int = within(1, 1024, default=2)
    seed: int = within(0, 2**32 - 1, default=5)
    world_settings: WorldConfig = field(default_factory=WorldConfig)
    layouts: tuple[str, ...] = ("straight", "curved", "intersection", "merge")
    scenarios: int = within(1, 100_000, default=3)
    start_steps: tuple[int, ...] = within(0, 599, default=(19,))
    animate: tuple[str, ...] = ("intersection",)
    split: str = "test"
    max_starts: int = within(1, 1_000_000, default=200)
    agents: str = "log"

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.world not in WORLDS:
            raise ValueError(f"world={self.world}: one of {list(WORLDS)}")
        if self.agents not in AGENTS_SAID:
            raise ValueError(f"agents={self.agents}: one of {list(AGENTS_SAID)}")

    @property
    def loop(self) -> LoopConfig:
        return LoopConfig(duration_s=self.duration_s, replan_s=self.replan_s)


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


def _drive(start: Start) -> tuple[int, dict[str, dict[str, float]], dict[str, Any] | None]:
    """Every driver from one start, and each run's metrics against the reference's."""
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
        metrics = {name: synthetic_metrics(run, runs[REFERENCE]) for name, run in runs.items()}
    else:
        path, record, scenario_id, step = start.scene
        scenario = _scenario(path, record, scenario_id)
        runs = {
            name: replay(scenario, step, driver, window, s.loop, s.agents)
            for name, driver in start.drivers.items()
        }
        metrics = {name: replay_metrics(run, runs[LOG]) for name, run in runs.items()}
    return start.number, metrics, (runs if start.drawn else None)


def closed_loop_report(cfg: DictConfig) -> Path:
    check_common(cfg)
    raw = cfg.report
    given = {"world_settings": synthetic_world(raw.get("world_settings")), "fit_data": None}
    s = settings_of(Settings, raw, "report", **given)
    window = Layout.read(ensure_cache(cfg.data)).settings
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if s.weights is None:
        raise ConfigError("report.weights: the weights.json of `train.py model=irl`")
    fit = fit_data(raw.get("fit_data"), cfg.data) if s.rankers else cfg.data
    rankers = fitted_rankers(s.rankers, fit, s.fit_windows)
    drivers: dict[str, Any] = window_drivers(s.weights, s.networks, rankers)
    if s.world == "synthetic":
        planted = s.world_settings.weight_vector / s.world_settings.temperature
        drivers = {
            REFERENCE: PlantedDriver(),
            "oracle + planted cost": PlannerDriver(planted, Oracle(), "oracle + planted cost"),
            NOBODY_REACTS: PlannerDriver(planted, Oracle(reacts=False), NOBODY_REACTS),
            **drivers,
        }
        drivers = chosen(drivers, s.drivers, REFERENCE)
        scenes: list[tuple[Any, ...]] = [
            (layout, index, step)
            for layout in s.layouts
            for index in range(s.scenarios)
            for step in s.start_steps
        ]
        drawn = [sc[0] in s.animate and sc[1] == 0 and sc[2] == s.start_steps[0] for sc in scenes]
    else:
        drivers = chosen({LOG: None, **drivers}, s.drivers, LOG)
        scenes = log_starts(Path(cfg.data.root), s.split, s.max_starts)
        drawn = [k == 0 for k in range(len(scenes))]
    starts = [
        Start(k, s, window, drivers, scene, draw)
        for k, (scene, draw) in enumerate(zip(scenes, drawn, strict=True))
    ]
    lines = _page(s, starts, out, str(cfg.data.root))
    report = out / ("closed_loop.md" if s.world == "synthetic" else "closed_loop_logs.md")
    report.write_text("\n".join(lines) + "\n")
    print(f"closed-loop report: {report}")
    return report


def synthetic_world(settings: Any) -> WorldConfig:
    """The world of ``report.world_settings``: ``WorldConfig``'s own names and groups
    (``{temperature: 0.25, slow_leader_share: 1.0, rules: {closing_share: 0.4}}``), each
    checked by type and range; None, the default world."""
    raw = (
        OmegaConf.to_container(settings, resolve=True)
        if isinstance(settings, DictConfig)
        else settings
    )
    return typed(WorldConfig, raw or {}, "report.world_settings")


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


# --- log replay's starts -----------------------------------------------------------------


def log_starts(root: Path, split: str, max_starts: int) -> list[tuple[Any, ...]]:
    """``(source path, record index, scenario id, current step)`` of the windows of
    ``split`` in a prepared folder's windows table, in scenario and step order."""
    columns = ["source_path", "source_record", "scenario_id", "current_step", "split"]
    try:
        table = pl.from_arrow(read_table(root, "windows").select(columns))
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"{root}: no readable windows table ({err}); prepare it first") from err
    assert isinstance(table, pl.DataFrame)
    windows = table.filter(pl.col("split") == split).sort("scenario_id", "current_step")
    if windows.height == 0:
        found = sorted(table.get_column("split").unique().to_list())
        raise InputError(f"{root}: no windows in split {split!r} (it has {found}); report.split=")
    rows = windows.head(max_starts).select(columns[:4]).rows()
    return [(str(p), int(i), str(s), int(t)) for p, i, s, t in rows]


def _scenario(path: str, index: int, scenario_id: str) -> Scenario:
    for record in read_scenarios(path):
        if record.record_index == index:
            if record.scenario is None or record.scenario.scenario_id != scenario_id:
                raise InputError(f"{path}: record {index} is not scenario {scenario_id}")
            return record.scenario
    raise InputError(f"{path}: no record {index}; the windows table is older than its source")


# --- the page ----------------------------------------------------------------------------


def _page(s: Settings, starts: list[Start], out: Path, root: str) -> list[str]:
    synthetic = s.world == "synthetic"
    reference = REFERENCE if synthetic else LOG
    started = time.perf_counter()
    executor = Executor(kind="process", workers=s.workers)
    results: list[Any] = [None] * len(starts)
    for done, (number, metrics, runs) in enumerate(executor.run(_drive, starts), 1):
        results[number] = (metrics, runs)
        print(f"closed loop{'' if synthetic else ' on logs'}: {done} of {len(starts)} starts")
    seconds = time.perf_counter() - started
    per_driver: dict[str, list[dict[str, float]]] = {}
    pictures = []
    for start, (metrics, runs) in zip(starts, results, strict=True):
        for name, values in metrics.items():
            per_driver.setdefault(name, []).append(values)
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
            f"({len(set(scenarios.tolist()))} scenarios); the other agents "
            f"{AGENTS_SAID[s.agents]}; up to {s.duration_s} s driven per run (cut where the "
            f"log ends), a decision every {s.replan_s} s; {seconds:.0f} s on {s.workers} "
            "processes. Means with 95 % intervals (scenarios resampled); ADE/FDE and "
            "progress against the logged AV (see cpbp/closed_loop/metrics.py for every "
            "definition).",
        ]
    shown = SHOWN if synthetic else SHOWN_LOGS
    return [
        *head,
        "",
        _table(per_driver, scenarios, shown),
        "",
        *[f"![{p}]({p})" for p in pictures],
    ]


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
    "overlap": ("overlap rate", "{:.2f}"),
    "off_lanes": ("off lanes", "{:.2f}"),
    "edge_crossings": ("road edges crossed", "{:.2f}"),
    "progress_m": ("progress (m)", "{:.1f}"),
    "progress_ratio": ("progress / log's", "{:.2f}"),
    "stalled": ("stalled", "{:.2f}"),
    "red_crossings": ("red/amber crossings", "{:.2f}"),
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
