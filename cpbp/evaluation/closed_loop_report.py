"""``python evaluate.py report=closed_loop``: drivers in the reactive world from the same
starts, the metrics of :mod:`cpbp.evaluation.closed_loop` as means with 95 % intervals
(starts resampled), and a GIF of one start per chosen layout, planted driver beside a
planner. Writes ``<out>/closed_loop.md`` and the GIFs.

Drivers: the planted driver (the reference every human-likeness metric is measured
against), the planner with the world's own rollouts (the oracle) and the planted cost at
the world's temperature, the planner with the learned cost (``report.weights``) and the
oracle, CTRV, or a CMP checkpoint (``report.checkpoint``) as predictions, the manual cost
with the oracle, and a driver that always brakes.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from cpbp.evaluation.closed_loop import METRICS, run_metrics
from cpbp.parts import group_option
from cpbp.planning.closed_loop import (
    AlwaysBrake,
    Driver,
    Loop,
    LoopConfig,
    PlannerDriver,
    PlantedDriver,
    WorldRollouts,
    run,
)
from cpbp.planning.planner import Planner
from cpbp.planning.predictors import CTRVPredictor
from cpbp.planning.rankers import load_weights
from cpbp.planning.scored import bootstrap_interval
from womd_tools.synth.world import WorldConfig

REFERENCE = "planted driver"


def drivers(r: dict[str, Any], world: WorldConfig) -> dict[str, Driver]:
    learned = load_weights(r["weights"])
    manual = group_option("ranker", "manual").weights
    out: dict[str, Driver] = {
        REFERENCE: PlantedDriver(),
        "oracle + planted cost": PlannerDriver(
            Planner(world.weight_vector / world.temperature, WorldRollouts()),
            "oracle + planted cost",
        ),
        "oracle + learned cost": PlannerDriver(
            Planner(learned, WorldRollouts()), "oracle + learned cost"
        ),
        "ctrv + learned cost": PlannerDriver(
            Planner(learned, CTRVPredictor()), "ctrv + learned cost"
        ),
        "oracle + manual cost": PlannerDriver(
            Planner(manual, WorldRollouts()), "oracle + manual cost"
        ),
        "always brake": AlwaysBrake(),
    }
    if r.get("checkpoint"):
        cmp = group_option("prediction", "cmp", checkpoint=r["checkpoint"])
        out["cmp + learned cost"] = PlannerDriver(Planner(learned, cmp), "cmp + learned cost")
    return out


def _start(
    job: tuple[dict[str, Any], str, int, int],
) -> tuple[dict[str, dict[str, float]], dict[str, Loop] | None]:
    """Every driver from one start; the loops too where the start is to be drawn."""
    r, layout, index, start = job
    world = WorldConfig()
    loop_cfg = LoopConfig(start_step=start, duration_s=r["duration_s"], replan_s=r["replan_s"])
    runs = {
        name: run(driver, layout=layout, index=index, seed=r["seed"], world=world, loop=loop_cfg)
        for name, driver in drivers(r, world).items()
    }
    metrics = {name: run_metrics(loop, runs[REFERENCE]) for name, loop in runs.items()}
    drawn = layout in r["animate"] and index == 0 and start == r["start_steps"][0]
    return metrics, (runs if drawn else None)


def closed_loop_report(cfg: DictConfig) -> Path:
    r: dict[str, Any] = OmegaConf.to_container(cfg.report, resolve=True)  # type: ignore[assignment]
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [
        (r, layout, index, start)
        for layout in r["layouts"]
        for index in range(r["scenarios"])
        for start in r["start_steps"]
    ]
    started = time.perf_counter()
    per_driver: dict[str, list[dict[str, float]]] = {}
    scenarios = []  # each start's scenario: the intervals resample scenarios, not starts
    pictures = []
    with ProcessPoolExecutor(max_workers=r["workers"]) as pool:
        for (_, layout, index, _), (metrics, loops) in zip(
            jobs, pool.map(_start, jobs), strict=True
        ):
            scenarios.append(f"{layout}/{index}")
            for name, values in metrics.items():
                per_driver.setdefault(name, []).append(values)
            if loops is not None:
                from cpbp.evaluation.closed_loop_animation import animate

                picture = f"closed_loop_{layout}.gif"
                animate(loops[REFERENCE], loops["oracle + learned cost"], out / picture)
                pictures.append(picture)
            print(f"closed loop: {len(per_driver[REFERENCE])} of {len(jobs)} starts")
    seconds = time.perf_counter() - started
    lines = [
        "# Closed loop in the reactive synthetic world",
        "",
        f"{len(jobs)} starts (seed {r['seed']}; layouts {', '.join(r['layouts'])}; "
        f"{r['scenarios']} scenarios each; start steps {r['start_steps']}), "
        f"{r['duration_s']} s driven per run, a decision every {r['replan_s']} s; "
        f"{seconds:.0f} s on {r['workers']} processes. Means with 95 % intervals (scenarios "
        "resampled); "
        "ADE/FDE, KL and cost gap are against the planted driver's run from the same start "
        "(see cpbp/evaluation/closed_loop.py for every definition).",
        "",
        _table(per_driver, np.array(scenarios)),
        "",
    ]
    lines += [f"![{p}]({p})" for p in pictures]
    report = out / "closed_loop.md"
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


def _table(per_driver: dict[str, list[dict[str, float]]], scenarios: np.ndarray) -> str:
    assert set(SHOWN) <= set(METRICS)
    header = "| driver | " + " | ".join(title for title, _ in SHOWN.values()) + " |"
    rows = [header, "|---|" + "---:|" * len(SHOWN)]
    for name, runs in per_driver.items():
        cells = []
        for key, (_, form) in SHOWN.items():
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
