"""The fusion experiment's report: ``python -m cpbp.evaluation.fusion_experiment OUT``.

Reads what ``experiments/fusion.sh`` left in ``OUT`` (the world's interaction table, the
prediction report's per-checkpoint figures, each seed's planning figures, the wall times)
and writes ``OUT/report.md``: the tables, and each of the issue's targets as met or missed
with the numbers. Intervals over seeds are 95 % t-intervals (``mean ± half-width``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from cpbp.evaluation.prediction import mean_interval

PLANNING_METRICS = ("top3_min_fde", "top3_accuracy")


def _by_fusion(rows: list[dict[str, Any]], key: str) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}
    for r in rows:
        if key in r:
            out.setdefault(str(r["fusion"]), []).append(float(r[key]))
    return out


def _overlap(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return abs(a[0] - b[0]) <= a[1] + b[1]


def prediction_targets(rows: list[dict[str, Any]]) -> list[str]:
    """The issue's prediction targets, early against none, each met or missed."""
    lines = []
    cf = _by_fusion(rows, "counterfactual_interacting_min_ade")
    if "early" in cf and "none" in cf:
        early, none = mean_interval(cf["early"]), mean_interval(cf["none"])
        gain = 1 - early[0] / none[0]
        verdict = "met" if gain >= 0.10 else "missed"
        lines.append(
            f"- Early fusion >= 10 % lower counterfactual minADE than none on the interacting "
            f"agents: **{verdict}** ({early[0]:.3f} ± {early[1]:.3f} vs {none[0]:.3f} ± "
            f"{none[1]:.3f} m, {gain:+.1%})."
        )
    logged = _by_fusion(rows, "logged_all_min_ade")
    if "early" in logged and "none" in logged:
        early, none = mean_interval(logged["early"]), mean_interval(logged["none"])
        verdict = "met" if early[0] < none[0] else "missed"
        lines.append(
            f"- Early fusion lower logged minADE overall: **{verdict}** ({early[0]:.3f} ± "
            f"{early[1]:.3f} vs {none[0]:.3f} ± {none[1]:.3f} m"
            f"{', intervals overlap' if _overlap(early, none) else ''})."
        )
    return lines


def planning_table(seed_files: list[Path]) -> tuple[list[str], list[str]]:
    """Per prediction model the planning figures over seeds, and the target's verdict."""
    figures: dict[str, dict[str, list[float]]] = {}
    for path in seed_files:
        for name, metrics in json.loads(path.read_text()).items():
            for metric in PLANNING_METRICS:
                figures.setdefault(name, {}).setdefault(metric, []).append(float(metrics[metric]))
    lines = [
        "| prediction / ranker | seeds | top-3 minFDE (m) | top-3 accuracy |",
        "|---|---:|---:|---:|",
    ]
    summary: dict[str, dict[str, tuple[float, float]]] = {}
    for name, metrics in figures.items():
        summary[name] = {m: mean_interval(v) for m, v in metrics.items()}
        cells = " | ".join(
            f"{summary[name][m][0]:.3f} ± {summary[name][m][1]:.3f}" for m in PLANNING_METRICS
        )
        lines.append(f"| {name} | {len(metrics['top3_min_fde'])} | {cells} |")
    verdicts = []
    cmp, noncond = summary.get("cmp/maxent"), summary.get("noncond/maxent")
    if cmp and noncond:
        fde_c, fde_n = cmp["top3_min_fde"], noncond["top3_min_fde"]
        better = fde_c[0] < fde_n[0] and not _overlap(fde_c, fde_n)
        verdicts.append(
            f"- Better planning with cmp-early than noncond (top-3 minFDE, intervals apart): "
            f"**{'met' if better else 'missed'}** ({fde_c[0]:.3f} ± {fde_c[1]:.3f} vs "
            f"{fde_n[0]:.3f} ± {fde_n[1]:.3f} m)."
        )
    return lines, verdicts


def write_report(out: Path) -> Path:
    rows = json.loads((out / "eval" / "prediction.json").read_text())
    seed_files = sorted((out / "planning").glob("seed*/planning.json"))
    planning, planning_verdicts = planning_table(seed_files)
    times = [line.split("\t") for line in (out / "times.tsv").read_text().splitlines() if line]
    total = sum(int(t) for _, t in times)
    epochs = _epochs(out)
    lines = [
        f"# Fusion experiment: {out}",
        "",
        "## How much the world's agents react to the AV",
        "",
        (out / "interaction.md").read_text().strip(),
        "",
        "## Prediction (test split; logged = under the plan the AV took, counterfactual = "
        "under the stored plans it did not take)",
        "",
        (out / "eval" / "prediction.md").read_text().strip(),
        "",
        *_ablation(out),
        "## Planning (max-ent IRL; test decision windows)",
        "",
        *planning,
        "",
        "## Targets",
        "",
        *prediction_targets(rows),
        *planning_verdicts,
        "",
        "## Runs",
        "",
        f"Epochs trained (early stopping, patience 2): {epochs}.",
        "",
        "| step | wall time (s) |",
        "|---|---:|",
        *[f"| {name} | {t} |" for name, t in times],
        f"| total | {total} |",
        "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(lines))
    return report


def _ablation(out: Path) -> list[str]:
    """The networks trained on the logged windows alone, if the run made them."""
    table = out / "eval_logged_only" / "prediction.md"
    if not table.is_file():
        return []
    return [
        "## Ablation: trained on the logged windows alone (first seed)",
        "",
        table.read_text().strip(),
        "",
    ]


def _epochs(out: Path) -> str:
    """Epochs each training ran, from its CSV log."""
    found = []
    for metrics in sorted(out.glob("train*/*/csv/version_*/metrics.csv")):
        lines = metrics.read_text().splitlines()
        header = lines[0].split(",")
        if "epoch" not in header:
            continue
        column = header.index("epoch")
        values = [int(float(x.split(",")[column])) for x in lines[1:] if x.split(",")[column]]
        run = "/".join(metrics.parts[-5:-3])
        found.append(f"{run} {max(values) + 1 if values else 0}")
    return ", ".join(found) if found else "unknown"


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m cpbp.evaluation.fusion_experiment OUT", file=sys.stderr)
        return 2
    report = write_report(Path(args[0]))
    print(report.read_text(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
