"""The planning evaluation: learned costs over proposals scored against each prediction
model, on the test windows of a cache. Writes ``<out>/planning.md`` and PNGs.

``python -m cpbp.planning.evaluate --data DIR --cmp CKPT --noncond CKPT --out DIR``

Definitions (per test window; the human trajectory is the AV's logged future):

- *label*: the proposal whose end point is closest to the human end point;
- *top-3 minFDE*: the smallest end-point distance to the human end point among the three
  most probable proposals (P ∝ exp(-w.f));
- *top-3 accuracy*: the label is among the three most probable proposals;
- *speed-intention accuracy*: the most probable proposal has the label's target speed;
- *lane-intention accuracy*: the most probable proposal has the label's lateral choice
  (keep, left, right).

Baseline: IDM + MOBIL (``cpbp/planning/baselines.py``), ranking proposals by its lane and
speed. Costs: ``maxent`` and ``maxmargin`` weights learned on the cache's train windows that are
``irl_eligible``, features computed against the same prediction model; ``manual``: all
weights 1. Predictions: ``cmp`` (conditional, early fusion checkpoint), ``noncond``
(``fusion=none`` checkpoint), ``ctrv``, ``oracle`` (the logged futures).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import matplotlib
import numpy as np

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.models.cmp import CMP
from cpbp.planning.baselines import (
    classifier_scores,
    idm_mobil_scores,
    regressor_scores,
    train_classifier,
    train_regressor,
)
from cpbp.planning.irl import fit_weights
from cpbp.planning.pictures import draw_plan
from cpbp.planning.pipeline import labels, predictions, proposal_features, proposals
from cpbp.planning.planner import Planner
from cpbp.training.cmp_module import load_network
from womd_tools.behaviour.features import FEATURE_NAMES, maxent_probabilities

matplotlib.use("Agg")
import matplotlib.pyplot as plt

METRICS = ("top3_min_fde", "top3_accuracy", "speed_accuracy", "lane_accuracy")


def scored_windows(split: CacheSplit, rows: np.ndarray, kind: str, network, batch_size: int = 32):
    """Features ``(W, M, 7)``, validity, labels, and the proposals' end points / intentions."""
    feats, valid, label, ends, speed, lateral, human, idm = [], [], [], [], [], [], [], []
    for start in range(0, len(rows), batch_size):
        batch = split.batch(rows[start : start + batch_size])
        plans = proposals(batch)
        feats.append(proposal_features(batch, plans, predictions(batch, plans, kind, network)))
        valid.append(plans.valid)
        label.append(labels(batch, plans))
        ends.append(plans.xy[:, :, -1])
        speed.append(plans.target_speed)
        lateral.append(np.broadcast_to(plans.lateral, plans.valid.shape))
        human.append(batch["plan_target"].numpy()[:, -1, :2])
        idm.append(idm_mobil_scores(batch, plans))
    return {
        k: np.concatenate(v)
        for k, v in {
            "features": feats,
            "valid": valid,
            "label": label,
            "ends": ends,
            "speed": speed,
            "lateral": lateral,
            "human": human,
            "idm_mobil": idm,
        }.items()
    }


def metrics(weights: np.ndarray, data: dict[str, np.ndarray]) -> dict[str, float]:
    return ranking_metrics(maxent_probabilities(data["features"] @ weights, data["valid"]), data)


def ranking_metrics(p: np.ndarray, data: dict[str, np.ndarray]) -> dict[str, float]:
    """The metrics of any ranking ``p`` ``(W, M)`` (higher first)."""
    top3 = np.argsort(-p, axis=1)[:, :3]
    w = np.arange(len(p))[:, None]
    fde = np.linalg.norm(data["ends"][w, top3] - data["human"][:, None], axis=-1).min(axis=1)
    best, label = top3[:, 0], data["label"]
    rows = np.arange(len(p))
    return {
        "top3_min_fde": float(fde.mean()),
        "top3_accuracy": float((top3 == label[:, None]).any(axis=1).mean()),
        "speed_accuracy": float((data["speed"][rows, best] == data["speed"][rows, label]).mean()),
        "lane_accuracy": float(
            (data["lateral"][rows, best] == data["lateral"][rows, label]).mean()
        ),
    }


def _bars(path: Path, title: str, rows: list[tuple[str, dict[str, float]]]) -> None:
    fig, axes = plt.subplots(1, 4, figsize=(13, 3))
    for ax, metric in zip(axes, METRICS, strict=True):
        ax.bar([name for name, _ in rows], [m[metric] for _, m in rows], color="#3b6ea8")
        ax.set_title(metric.replace("_", " "))
        ax.tick_params(axis="x", rotation=30)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _pictures(out, test, rows, learned, networks) -> list[str]:
    """Scored proposals of a few test windows under the max-ent cost (Fig. 7)."""
    kind = "cmp" if "maxent/cmp" in learned else "oracle"
    net = networks.get(kind)
    planner = Planner(learned[f"maxent/{kind}"], net, kind)
    lines = []
    for i in rows.tolist():
        window = test.batch([i])
        plan = planner.plan(window)
        predicted = predictions(window, plan.proposals, kind, net).xy[0, plan.choice]
        name = f"proposals_{i}.png"
        draw_plan(
            window,
            plan,
            predicted,
            out / name,
            f"test window {i}: {kind} predictions, "
            f"max-ent cost; chosen p = {plan.probabilities[plan.choice]:.2f}",
        )
        lines += [f"![test window {i}]({name})", ""]
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--data", default="outputs/synth_small")
    parser.add_argument("--cmp", type=Path, help="early-fusion CMP checkpoint")
    parser.add_argument("--noncond", type=Path, help="fusion=none CMP checkpoint")
    parser.add_argument("--out", type=Path, default=Path("outputs/planning"))
    parser.add_argument("--max-windows", type=int, default=400)
    args = parser.parse_args(argv)
    folder = cache_dir(args.data)
    train, test = CacheSplit(folder, "train"), CacheSplit(folder, "test")
    eligible = np.flatnonzero(train.array("irl_eligible"))
    train_rows = eligible[: args.max_windows]
    test_rows = np.arange(min(len(test), args.max_windows))
    networks = {"cmp": args.cmp, "noncond": args.noncond, "ctrv": None, "oracle": None}
    results: dict[tuple[str, str], dict[str, float]] = {}
    timings: dict[str, float] = {}
    learned: dict[str, np.ndarray] = {}
    loaded: dict[str, CMP | None] = {}  # each network loaded once, for scoring and pictures
    for kind, checkpoint in networks.items():
        if kind in ("cmp", "noncond") and checkpoint is None:
            continue
        net = loaded[kind] = load_network(checkpoint) if checkpoint is not None else None
        start = time.perf_counter()
        fit = scored_windows(train, train_rows, kind, net)
        evaluate = scored_windows(test, test_rows, kind, net)
        timings[f"features + predictions ({kind}), per window"] = (
            (time.perf_counter() - start) / (len(train_rows) + len(test_rows)) * 1000
        )
        for cost in ("maxent", "maxmargin", "manual"):
            if cost == "manual":
                weights = np.ones(len(FEATURE_NAMES))
            else:
                start = time.perf_counter()
                weights = fit_weights(fit["features"], fit["valid"], fit["label"], objective=cost)
                timings[f"IRL, 500 steps ({cost}, {kind})"] = (time.perf_counter() - start) * 1000
            learned[f"{cost}/{kind}"] = weights
            results[(kind, cost)] = metrics(weights, evaluate)
        if kind == "oracle":  # the model-based baseline sees current states only
            results[("(none)", "IDM + MOBIL")] = ranking_metrics(evaluate["idm_mobil"], evaluate)
        if kind == "cmp" or (kind == "oracle" and args.cmp is None):
            classifier = train_classifier(fit)
            results[(kind, "NN classifier")] = ranking_metrics(
                classifier_scores(classifier, evaluate), evaluate
            )
            regressor = train_regressor(fit)
            results[(kind, "NN regressor")] = ranking_metrics(
                regressor_scores(regressor, evaluate), evaluate
            )
    args.out.mkdir(parents=True, exist_ok=True)
    lines = [
        f"# Planning evaluation: {args.data}",
        "",
        f"{len(train_rows)} IRL windows, {len(test_rows)} test windows.",
        "",
        "| prediction | cost | top-3 minFDE (m) | "
        "top-3 accuracy | speed accuracy | lane accuracy |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for (kind, cost), m in results.items():
        lines.append(
            f"| {kind} | {cost} | {m['top3_min_fde']:.2f} | {100 * m['top3_accuracy']:.1f} % | "
            f"{100 * m['speed_accuracy']:.1f} % | {100 * m['lane_accuracy']:.1f} % |"
        )
    lines += ["", "| timing | ms |", "|---|---:|"]
    lines += [f"| {name} | {ms:.1f} |" for name, ms in timings.items()]
    lines += [
        "",
        "| weights | " + " | ".join(FEATURE_NAMES) + " |",
        "|---|" + "---:|" * len(FEATURE_NAMES),
    ]
    lines += [
        f"| {name} | " + " | ".join(f"{v:.2f}" for v in w) + " |" for name, w in learned.items()
    ]
    lines += ["", "![by prediction](by_prediction.png)", "", "![by cost](by_cost.png)", ""]
    lines += _pictures(args.out, test, test_rows[:3], learned, loaded)
    (args.out / "planning.md").write_text("\n".join(lines))
    _bars(
        args.out / "by_prediction.png",
        "max-ent cost, by prediction model (Fig. 8)",
        [(k, m) for (k, c), m in results.items() if c == "maxent"],
    )
    reference = "cmp" if ("cmp", "maxent") in results else "oracle"
    _bars(
        args.out / "by_cost.png",
        f"{reference} predictions, by cost (Fig. 9)",
        [(c, m) for (k, c), m in results.items() if k == reference],
    )
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
