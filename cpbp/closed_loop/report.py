"""``python evaluate.py report=closed_loop``: drivers from the same starts, in the reactive
synthetic world (``report.world=synthetic``) or on the logged scenes of a prepared folder
(``report.world=logs``, the windows of ``data``'s ``report.split``); the metrics as means
with 95 % intervals (scenarios resampled) and a GIF of the first start beside the
reference. Writes ``<out>/closed_loop.md`` (``closed_loop_logs.md``) and the GIFs.

Every window driver builds its windows with the settings of ``data``'s cache (its
``layout.json``): the cache the learned cost and the networks were trained on.

Drivers, in both worlds: the planner with the learned cost (``report.weights``) and the
oracle (the world's rollouts, or the logged futures), CTRV, or the CMP checkpoints of
``report.networks`` (a conditional and a non-conditional one) as predictions; every ranker of
``report.rankers`` with the oracle, fitted on the IRL windows of ``report.fit_data``'s
cache with the logged futures (as ``report=planning`` fits them); and a driver that always
brakes. The synthetic world adds its planted driver (the reference) and the planner with
the planted cost; log replay has the log as its reference. ``report.drivers`` runs only the
drivers it names (the reference always runs): rows added to a table made before, from the
same starts.
"""

from __future__ import annotations

import multiprocessing
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
import polars as pl
from omegaconf import DictConfig, OmegaConf

from cpbp.closed_loop.drivers import AlwaysBrake, Oracle, PlannerDriver, RankerDriver, WindowDriver
from cpbp.closed_loop.log_metrics import REPLAY_METRICS, replay_metrics
from cpbp.closed_loop.logs import Replay, ReplayConfig, replay
from cpbp.closed_loop.metrics import METRICS, run_metrics
from cpbp.closed_loop.synthetic import Driver, Loop, LoopConfig, PlantedDriver, run
from cpbp.data.cache import CacheSplit
from cpbp.parts import group_option
from cpbp.planning.predictors import CTRVPredictor, LoggedFuturePredictor
from cpbp.planning.rankers import load_weights
from cpbp.planning.run import decision_rows
from cpbp.planning.scored import score_windows
from cpbp.settings import check_common, settings_of
from cpbp.tasks import decisions_file, ensure_cache
from womd_tools.cache.store import Layout
from womd_tools.cache.window import WindowSettings
from womd_tools.configs import check_ranges, conf_dir, typed, within
from womd_tools.errors import ConfigError, InputError
from womd_tools.scenario.reader import read_scenarios
from womd_tools.stats import bootstrap_interval
from womd_tools.synth.world import WorldConfig
from womd_tools.tables.content import read_table

REFERENCE = "planted driver"
AGENTS_SAID = {"log": "replayed from the log", "idm": "driven by IDM along their logged paths"}
LOG = "log"
WORLDS = ("synthetic", "logs")
D = TypeVar("D")
J = TypeVar("J")
R = TypeVar("R")


def _fit_data(r: dict[str, Any], data: DictConfig) -> DictConfig:
    """The data the rankers are fitted on: ``report.fit_data``, a ``conf/data`` option by
    name or a data config of its own, or (null) the evaluation's own."""
    given = r.get("fit_data")
    if given is None:
        return data
    if isinstance(given, dict):
        return OmegaConf.create(given)
    path = conf_dir() / "data" / f"{given}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"report.fit_data={given}: no such data option; known: {known}")
    node = OmegaConf.load(path)
    assert isinstance(node, DictConfig)
    return node


def fitted_rankers(r: dict[str, Any], data: DictConfig) -> dict[str, WindowDriver]:
    """Every ranker of ``report.rankers`` fitted on the fit data's IRL windows, as a driver
    with the oracle."""
    if not r["rankers"]:
        return {}
    fit = _fit_data(r, data)
    split = CacheSplit(ensure_cache(fit), "train")
    if len(split) == 0:
        raise InputError(
            f"{fit.root}: no train split to fit the rankers on; name a data option that has "
            "one (report.fit_data=synth_small) or report.rankers=[]"
        )
    rows = decision_rows(split, decisions_file(fit), eligible_only=True)[: r["fit_windows"]]
    train = score_windows(split, rows, LoggedFuturePredictor())
    out: dict[str, WindowDriver] = {}
    for name in r["rankers"]:
        ranker = group_option("ranker", name)
        ranker.fit(train)
        out[f"{ranker.name} + oracle"] = RankerDriver(ranker, Oracle(), f"{ranker.name} + oracle")
    print(f"closed loop: {len(out)} rankers fitted on {len(train)} windows of {fit.root}")
    return out


def window_drivers(r: dict[str, Any], data: DictConfig) -> dict[str, WindowDriver]:
    learned = load_weights(r["weights"])
    out: dict[str, WindowDriver] = {
        "oracle + learned cost": PlannerDriver(learned, Oracle(), "oracle + learned cost"),
        "ctrv + learned cost": PlannerDriver(learned, CTRVPredictor(), "ctrv + learned cost"),
    }
    for kind, checkpoint in (r.get("networks") or {}).items():  # cmp, noncond
        if checkpoint:
            name = f"{kind} + learned cost"
            predictor = group_option("prediction", kind, checkpoint=checkpoint)
            out[name] = PlannerDriver(learned, predictor, name)
    return out | fitted_rankers(r, data) | {"always brake": AlwaysBrake()}


def chosen(drivers: dict[str, D], names: list[str] | None, reference: str) -> dict[str, D]:
    """The drivers ``report.drivers`` names, the reference first (every one for null)."""
    if names is None:
        return drivers
    if not names:  # the reference alone compares nothing (and its GIF has no other side)
        raise ConfigError("report.drivers=[]: name at least one driver, or null for every one")
    if unknown := sorted(set(names) - set(drivers)):
        known = list(drivers)
        raise ConfigError(f"report.drivers: no such drivers {unknown}; the drivers: {known}")
    return {n: d for n, d in drivers.items() if n == reference or n in names}


# --- the synthetic world ---------------------------------------------------------------

# The planted cost scoring every proposal against the world's rollout under the one that
# carries on: what the reaction is worth when driving.
NOBODY_REACTS = "non-reactive oracle + planted cost"


def synthetic_world(settings: dict[str, Any] | None) -> WorldConfig:
    """The world of ``report.world_settings``: ``WorldConfig``'s own names and groups
    (``{temperature: 0.25, slow_leader_share: 1.0, rules: {closing_share: 0.4}}``), each
    checked by type and range; None, the default world."""
    return typed(WorldConfig, settings or {}, "report.world_settings")


def _synthetic_start(
    job: tuple[dict[str, Any], WindowSettings, dict[str, Driver], str, int, int],
) -> tuple[dict[str, dict[str, float]], dict[str, Loop] | None]:
    """Every driver from one start; the loops too where the start is to be drawn."""
    r, settings, drivers, layout, index, start = job
    world = synthetic_world(r["world_settings"])
    loop_cfg = LoopConfig(start_step=start, duration_s=r["duration_s"], replan_s=r["replan_s"])
    where = {"layout": layout, "index": index, "seed": r["seed"]}
    runs = {
        name: run(driver, **where, settings=settings, world=world, loop=loop_cfg)
        for name, driver in drivers.items()
    }
    metrics = {name: run_metrics(loop, runs[REFERENCE]) for name, loop in runs.items()}
    drawn = layout in r["animate"] and index == 0 and start == r["start_steps"][0]
    return metrics, (runs if drawn else None)


def _each(function: Callable[[J], R], jobs: list[J], workers: int) -> Iterator[R]:
    """``function`` of every start, in order: here for one worker, else in that many
    spawned processes. Not forked: a child forked from a process whose torch has started
    its thread pool (the rankers are fitted here) can wait forever inside torch."""
    if workers == 1:
        yield from map(function, jobs)
        return
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=spawn) as pool:
        yield from pool.map(function, jobs)


def _synthetic(
    r: dict[str, Any], settings: WindowSettings, drivers: dict[str, WindowDriver], out: Path
) -> list[str]:
    world = synthetic_world(r["world_settings"])
    planted = world.weight_vector / world.temperature
    every: dict[str, Driver] = {
        REFERENCE: PlantedDriver(),
        "oracle + planted cost": PlannerDriver(planted, Oracle(), "oracle + planted cost"),
        NOBODY_REACTS: PlannerDriver(planted, Oracle(reacts=False), NOBODY_REACTS),
        **drivers,
    }
    every = chosen(every, r.get("drivers"), REFERENCE)
    jobs = [
        (r, settings, every, layout, index, start)
        for layout in r["layouts"]
        for index in range(r["scenarios"])
        for start in r["start_steps"]
    ]
    started = time.perf_counter()
    per_driver: dict[str, list[dict[str, float]]] = {}
    scenarios = []  # each start's scenario: the intervals resample scenarios, not starts
    pictures = []
    results = _each(_synthetic_start, jobs, r["workers"])
    for job, (metrics, loops) in zip(jobs, results, strict=True):
        layout, index = job[3], job[4]
        scenarios.append(f"{layout}/{index}")
        for name, values in metrics.items():
            per_driver.setdefault(name, []).append(values)
        if loops is not None:
            pictures.append(_picture(out, f"closed_loop_{layout}.gif", loops, REFERENCE))
        print(f"closed loop: {len(per_driver[REFERENCE])} of {len(jobs)} starts")
    seconds = time.perf_counter() - started
    return [
        "# Closed loop in the reactive synthetic world",
        "",
        f"{len(jobs)} starts (seed {r['seed']}; layouts {', '.join(r['layouts'])}; "
        f"{r['scenarios']} scenarios each; start steps {r['start_steps']}"
        + (f"; world settings {r['world_settings']}" if r["world_settings"] else "")
        + "), "
        f"{r['duration_s']} s driven per run, a decision every {r['replan_s']} s; "
        f"{seconds:.0f} s on {r['workers']} processes. Means with 95 % intervals (scenarios "
        "resampled); "
        "ADE/FDE, KL and cost gap are against the planted driver's run from the same start "
        "(see cpbp/closed_loop/metrics.py for every definition).",
        "",
        _table(per_driver, np.array(scenarios), SHOWN),
        "",
        *[f"![{p}]({p})" for p in pictures],
    ]


# --- log replay ------------------------------------------------------------------------


def log_starts(root: Path, split: str, max_starts: int) -> list[tuple[str, int, str, int]]:
    """``(source path, record index, scenario id, current step)`` of the windows of
    ``split`` in a prepared folder's windows table, in scenario and step order."""
    columns = ["source_path", "source_record", "scenario_id", "current_step", "split"]
    try:
        table = pl.from_arrow(read_table(root, "windows").select(columns))
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"{root}: no readable windows table ({err}); prepare it first") from err
    assert isinstance(table, pl.DataFrame)
    chosen = table.filter(pl.col("split") == split).sort("scenario_id", "current_step")
    if chosen.height == 0:
        found = sorted(table.get_column("split").unique().to_list())
        raise InputError(f"{root}: no windows in split {split!r} (it has {found}); report.split=")
    rows = chosen.head(max_starts).select(columns[:4]).rows()
    return [(str(p), int(i), str(s), int(t)) for p, i, s, t in rows]


def _scenario(path: str, index: int, scenario_id: str) -> Any:
    for record in read_scenarios(path):
        if record.record_index == index:
            if record.scenario is None or record.scenario.scenario_id != scenario_id:
                raise InputError(f"{path}: record {index} is not scenario {scenario_id}")
            return record.scenario
    raise InputError(f"{path}: no record {index}; the windows table is older than its source")


def _log_start(
    job: tuple[dict[str, Any], WindowSettings, dict[str, WindowDriver], tuple[Any, ...], bool],
) -> tuple[dict[str, dict[str, float]], dict[str, Replay] | None]:
    r, settings, drivers, (path, index, scenario_id, step), drawn = job
    scenario = _scenario(path, index, scenario_id)
    cfg = ReplayConfig(duration_s=r["duration_s"], replan_s=r["replan_s"], agents=r["agents"])
    runs = {LOG: replay(scenario, step, None, settings, cfg)}
    runs |= {name: replay(scenario, step, d, settings, cfg) for name, d in drivers.items()}
    metrics = {name: replay_metrics(each, runs[LOG]) for name, each in runs.items()}
    return metrics, (runs if drawn else None)


def _logs(
    r: dict[str, Any],
    data: DictConfig,
    settings: WindowSettings,
    drivers: dict[str, WindowDriver],
    out: Path,
) -> list[str]:
    starts = log_starts(Path(data.root), r["split"], r["max_starts"])
    drivers = chosen(drivers, r.get("drivers"), LOG)
    jobs = [(r, settings, drivers, start, k == 0) for k, start in enumerate(starts)]
    started = time.perf_counter()
    per_driver: dict[str, list[dict[str, float]]] = {}
    pictures = []
    for metrics, runs in _each(_log_start, jobs, r["workers"]):
        for name, values in metrics.items():
            per_driver.setdefault(name, []).append(values)
        if runs is not None:
            pictures.append(_picture(out, "closed_loop_logs.gif", runs, LOG))
        print(f"closed loop on logs: {len(per_driver[LOG])} of {len(jobs)} starts")
    seconds = time.perf_counter() - started
    scenarios = np.array([s[2] for s in starts])
    others = AGENTS_SAID[r["agents"]]
    return [
        "# Closed loop on logged scenes",
        "",
        f"{len(starts)} starts: the windows of split {r['split']} of {data.root} "
        f"({len(set(scenarios.tolist()))} scenarios); the other agents {others}; "
        f"up to {r['duration_s']} s driven per run (cut where the log ends), a decision "
        f"every {r['replan_s']} s; {seconds:.0f} s on {r['workers']} processes. Means with "
        "95 % intervals (scenarios resampled); ADE/FDE and progress against the logged AV "
        "(see cpbp/closed_loop/log_metrics.py for every definition).",
        "",
        _table(per_driver, scenarios, SHOWN_LOGS),
        "",
        *[f"![{p}]({p})" for p in pictures],
    ]


# --- the page --------------------------------------------------------------------------


def _picture(out: Path, name: str, runs: dict[str, Any], reference: str) -> str:
    from cpbp.closed_loop.animation import animate

    # the planner with the learned cost and the oracle, or the first row report.drivers kept
    others = [n for n in runs if n != reference]
    other = "oracle + learned cost" if "oracle + learned cost" in runs else others[0]
    animate(runs[reference], runs[other], out / name, (f"{reference} (reference)", other))
    return name


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=closed_loop``'s numeric settings (conf/report/closed_loop.yaml)."""

    fit_windows: int = within(1, 1_000_000, default=400)
    duration_s: float = within(0, 60, default=8.0, low_open=True)
    replan_s: float = within(0.1, 20, default=1.0)
    workers: int = within(1, 1024, default=2)
    seed: int = within(0, 2**32 - 1, default=5)
    scenarios: int = within(1, 100_000, default=3)
    start_steps: tuple[int, ...] = within(0, 599, default=(19,))
    max_starts: int = within(1, 1_000_000, default=200)

    def __post_init__(self) -> None:
        check_ranges(self)


def closed_loop_report(cfg: DictConfig) -> Path:
    check_common(cfg)
    settings_of(Settings, cfg.report, "report")
    r: dict[str, Any] = OmegaConf.to_container(cfg.report, resolve=True)  # type: ignore[assignment]
    if r["world"] not in WORLDS:
        raise ConfigError(f"report.world={r['world']}: one of {list(WORLDS)}")
    settings = Layout.read(ensure_cache(cfg.data)).settings
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    drivers = window_drivers(r, cfg.data)
    if r["world"] == "synthetic":
        lines, report = _synthetic(r, settings, drivers, out), out / "closed_loop.md"
    else:
        lines, report = _logs(r, cfg.data, settings, drivers, out), out / "closed_loop_logs.md"
    report.write_text("\n".join(lines) + "\n")
    print(f"closed-loop report: {report}")
    return report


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
assert set(SHOWN) <= set(METRICS)
assert set(SHOWN_LOGS) <= set(REPLAY_METRICS)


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
