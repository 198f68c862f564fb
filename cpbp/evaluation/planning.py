"""The planning report: every ranker with every prediction model, on the test windows of a
cache. Writes ``<out>/planning.md`` and PNGs.

``python evaluate.py report=planning report.networks.cmp=CKPT report.networks.noncond=CKPT``

Test windows are filtered like the IRL windows (``report.test_filter``); the metrics are
defined in :func:`cpbp.planning.scored.per_window_metrics` (top-3 minFDE, top-3 accuracy,
longitudinal and lateral intention accuracy as in the paper's Table 2, and the stricter
ten-bin speed accuracy), each with a 95 % interval from resampling test scenarios.

Each prediction model (``conf/prediction/NAME.yaml``) gets one planning run
(:mod:`cpbp.planning.run`): its features of the IRL and test windows computed once, every
ranker (``conf/ranker/NAME.yaml``) fitted and scored on them. Rankers that ignore
predictions (IDM + MOBIL) run once, beside the first prediction model.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import matplotlib
import numpy as np
from omegaconf import DictConfig

from cpbp.data.cache import CacheSplit
from cpbp.parts import group_option
from cpbp.planning.pictures import draw_plan
from cpbp.planning.planner import Planner
from cpbp.planning.predictors import RowPredictor, WorldRolloutPredictor, missing_world_rollouts
from cpbp.planning.rankers import RANKERS, LinearCost
from cpbp.planning.run import run_planning
from cpbp.planning.scored import METRICS, per_window_metrics
from cpbp.settings import check_common, settings_of
from cpbp.tasks import decisions_file, ensure_cache
from womd_tools.behaviour.features import feature_names
from womd_tools.configs import check_ranges, within
from womd_tools.errors import ConfigError
from womd_tools.stats import bootstrap_interval

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def _bars(path: Path, title: str, rows: list[tuple[str, dict[str, float]]]) -> None:
    fig, axes = plt.subplots(1, len(METRICS), figsize=(16, 3))
    for ax, metric in zip(axes, METRICS, strict=True):
        names = [name for name, _ in rows]
        mean = np.array([m[metric] for _, m in rows])
        low = np.array([m[f"{metric}_low"] for _, m in rows])
        high = np.array([m[f"{metric}_high"] for _, m in rows])
        # A percentile interval of few scenarios can miss the mean itself: no negative bars.
        spread = np.maximum(np.stack([mean - low, high - mean]), 0.0)
        ax.bar(names, mean, yerr=spread, capsize=3, color="#3b6ea8")
        ax.set_title(metric.replace("_", " "))
        ax.tick_params(axis="x", rotation=30)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pictures(out: Path, test: CacheSplit, rows: np.ndarray, planner: Planner) -> list[str]:
    """Scored proposals of a few of the scored test windows (Fig. 7)."""
    lines = []
    name = planner.predictor.name
    for i in rows.tolist():
        window = test.batch([i])
        plan = planner.plan(window)
        picture = f"proposals_{i}.png"
        draw_plan(
            window,
            plan,
            plan.predicted.xy[0, plan.choice],
            out / picture,
            f"test window {i}: {name} predictions, "
            f"max-ent cost; chosen p = {plan.probabilities[plan.choice]:.2f}",
        )
        lines += [f"![test window {i}]({picture})", ""]
    return lines


def _cell(m: dict[str, float], name: str) -> str:
    scale, unit = (1.0, "") if name == "top3_min_fde" else (100.0, " %")
    low, high = scale * m[f"{name}_low"], scale * m[f"{name}_high"]
    return f"{scale * m[name]:.1f}{unit} [{low:.1f}, {high:.1f}]"


def _table(results: dict[tuple[str, str], dict[str, float]]) -> list[str]:
    lines = [
        "| prediction | ranker | top-3 minFDE (m) | top-3 accuracy | longitudinal accuracy | "
        "lateral accuracy | speed-bin accuracy |",
        "|---|---|---:|---:|---:|---:|---:|",
    ]
    for (kind, ranker), m in results.items():
        lines.append(f"| {kind} | {ranker} | " + " | ".join(_cell(m, n) for n in METRICS) + " |")
    return lines


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=planning``'s settings (conf/report/planning.yaml)."""

    predictions: tuple[str, ...] = ("cmp", "noncond", "ctrv", "oracle", "world")
    rankers: tuple[str, ...] = RANKERS
    networks: dict[str, str | None] = field(default_factory=dict)
    max_windows: int = within(1, 10_000_000, default=400)
    test_filter: str = "irl_eligible"
    pictures: int = within(0, 1000, default=3)

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.test_filter not in ("irl_eligible", "all"):
            raise ValueError(f"test_filter must be irl_eligible or all, got {self.test_filter!r}")


def _headroom(hits: dict[tuple[str, str], np.ndarray], scenarios: np.ndarray) -> list[str]:
    """World minus oracle top-3 accuracy per ranker, paired over the same test windows."""
    rankers = [r for kind, r in hits if kind == "world" and ("oracle", r) in hits]
    if not rankers:
        return []
    lines = [
        "",
        "Reaction headroom: top-3 accuracy with the world's rollouts under each proposal "
        "minus with the logged futures (the reaction to the plan taken, which favours it: "
        "womd_tools/synth/headroom.py), the same test windows, points [95 % CI].",
        "",
        "| ranker | world - oracle |",
        "|---|---:|",
    ]
    for ranker in rankers:
        gap = hits[("world", ranker)] - hits[("oracle", ranker)]
        low, high = bootstrap_interval(gap, scenarios)
        cell = f"{100 * gap.mean():+.1f} [{100 * low:+.1f}, {100 * high:+.1f}]"
        lines.append(f"| {ranker} | {cell} |")
    return lines


def planning_report(cfg: DictConfig) -> Path:
    check_common(cfg)
    r = settings_of(Settings, cfg.report, "report")
    folder = ensure_cache(cfg.data)
    out = Path(cfg.out)
    results: dict[tuple[str, str], dict[str, float]] = {}
    timings: dict[str, float] = {}
    learned: dict[str, np.ndarray] = {}
    planners: dict[str, Planner] = {}
    counts, sizes = "", {}
    test_rows = np.zeros(0, np.int64)  # the scored test windows: the same for every predictor
    hits: dict[tuple[str, str], np.ndarray] = {}  # per test window, world and oracle rows
    notes: list[str] = []
    test_scenarios = np.zeros(0, str)
    model_free_done = False
    for kind in r.predictions:
        extra = {}
        if kind in r.networks:
            if r.networks[kind] is None:
                continue
            extra["checkpoint"] = r.networks[kind]
        if kind == "world":  # the data's own world, where it stores what the row needs
            path = cfg.data.get("counterfactuals")
            if reason := missing_world_rollouts(None if path is None else Path(path)):
                print(f"planning: world: left out ({reason})", flush=True)
                continue
            extra |= {"counterfactuals": cfg.data.counterfactuals, "prep_root": cfg.data.root}
        predictor = group_option("prediction", kind, **extra)
        rankers = {}
        for name in r.rankers:
            ranker = group_option("ranker", name)
            if ranker.uses_predictions or not model_free_done:
                rankers[name] = ranker
        # progress: scoring thousands of windows under a network takes minutes on a CPU
        print(f"planning: {kind}: scoring and ranking ({', '.join(rankers)})", flush=True)
        started = time.perf_counter()
        run = run_planning(
            folder, predictor, rankers, r.max_windows, r.test_filter, decisions_file(cfg.data)
        )
        print(
            f"planning: {kind}: {len(run.train)} IRL and {len(run.test)} test windows in "
            f"{time.perf_counter() - started:.0f} s",
            flush=True,
        )
        counts = f"{len(run.train)} IRL windows, {len(run.test)} test windows."
        if isinstance(predictor, WorldRolloutPredictor) and predictor.not_offered:
            notes.append(
                f"world: {predictor.not_offered} of the {predictor.offered} valid proposals "
                "scored were not offered by the world's AV (lane changes the maps stage "
                "offers where the world has no neighbour lane); they have the logged futures."
            )
        sizes = {"irl_windows": len(run.train), "test_windows": len(run.test)}
        test_rows = run.test.rows
        timings.update(run.timings_ms)
        for name, ranker in rankers.items():
            row = predictor.name if ranker.uses_predictions else "(none)"
            results[(row, ranker.name)] = run.metrics[name]
            if predictor.name in ("world", "oracle") and ranker.uses_predictions:
                hits[(row, ranker.name)] = per_window_metrics(ranker.scores(run.test), run.test)[
                    "top3_accuracy"
                ]
                test_scenarios = run.test.scenario
            model_free_done |= not ranker.uses_predictions
            if isinstance(ranker, LinearCost):
                learned[f"{ranker.name}/{predictor.name}"] = ranker.weights
                if ranker.name == "maxent" and not isinstance(predictor, RowPredictor):
                    planners[predictor.name] = Planner(ranker.weights, predictor)
    if not results:
        raise ConfigError("report.predictions: nothing to run (CMP networks are all null)")
    out.mkdir(parents=True, exist_ok=True)
    lines = [f"# Planning evaluation: {cfg.data.root}", "", counts, ""]
    lines += ["Means with 95 % scenario-bootstrap intervals.", "", *_table(results)]
    lines += _headroom(hits, test_scenarios)
    lines += [f"\n{note}" for note in notes]
    lines += ["", "| timing | ms |", "|---|---:|"]
    lines += [f"| {name} | {ms:.1f} |" for name, ms in timings.items()]
    lines += ["", "| weights | " + " | ".join(feature_names()) + " |"]
    lines += ["|---|" + "---:|" * len(feature_names())]
    lines += [f"| {n} | " + " | ".join(f"{v:.2f}" for v in w) + " |" for n, w in learned.items()]
    lines += ["", "![by prediction](by_prediction.png)", "", "![by ranker](by_ranker.png)", ""]
    if planners and r.pictures:
        planner = planners.get("cmp") or next(iter(planners.values()))
        lines += _pictures(out, CacheSplit(folder, "test"), test_rows[: r.pictures], planner)
    report = out / "planning.md"
    report.write_text("\n".join(lines))
    figures = {f"{kind}/{ranker}": m for (kind, ranker), m in results.items()}
    (out / "planning.json").write_text(json.dumps(figures, indent=1))
    (out / "counts.json").write_text(json.dumps(sizes))
    _bars(
        out / "by_prediction.png",
        "max-ent cost, by prediction model (Fig. 8)",
        [(k, m) for (k, c), m in results.items() if c == "maxent"],
    )
    reference = "cmp" if ("cmp", "maxent") in results else next(iter(results))[0]
    _bars(
        out / "by_ranker.png",
        f"{reference} predictions, by ranker (Fig. 9)",
        [(c, m) for (k, c), m in results.items() if k == reference],
    )
    print("\n".join(lines))
    return report
