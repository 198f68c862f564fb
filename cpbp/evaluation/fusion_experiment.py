"""The fusion experiment's report: ``python -m cpbp.evaluation.fusion_experiment OUT``.

Reads what ``python study.py study=fusion`` (its last step) left in ``OUT``, its
``study.root``: the world's interaction table, the prediction report's per-checkpoint
figures for the seeded runs and for the variants, each seed's planning figures, the wall
times. Writes ``OUT/report.md``: the tables, and each of issue 26's targets as met or
missed with the numbers. Intervals over seeds are 95 % t-intervals (``mean ± half-width``).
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


def response_ratios(rows: list[dict[str, Any]]) -> dict[str, list[float]]:
    """Per fusion, each run's followers' response as a share of the truth."""
    out: dict[str, list[float]] = {}
    for r in rows:
        if r.get("follower_gap_true_m"):
            ratio = float(r["follower_gap_predicted_m"]) / float(r["follower_gap_true_m"])
            out.setdefault(str(r["fusion"]), []).append(ratio)
    return out


def prediction_targets(rows: list[dict[str, Any]]) -> list[str]:
    """The issue's prediction targets, early against none, each met or missed."""
    lines = []
    ratios = response_ratios(rows)
    if "early" in ratios:
        mean, half = mean_interval(ratios["early"])
        blind = mean_interval(ratios.get("none", [0.0]))[0]
        met = mean >= 0.5 and mean - half >= 0.3
        lines.append(
            f"- Early fusion's followers' response >= 50 % of the truth, lower interval bound "
            f">= 30 %: **{'met' if met else 'missed'}** ({mean:.1%} ± {half:.1%} over "
            f"{len(ratios['early'])} seeds; none {blind:.1%})."
        )
    cf = _by_fusion(rows, "counterfactual_interacting_min_ade")
    if "early" in cf and "none" in cf:
        early, none = mean_interval(cf["early"]), mean_interval(cf["none"])
        gain = 1 - early[0] / none[0]
        met = gain >= 0.10 and not _overlap(early, none)
        lines.append(
            f"- Early fusion >= 10 % lower counterfactual minADE than none on the interacting "
            f"agents, intervals apart: **{'met' if met else 'missed'}** ({early[0]:.3f} ± "
            f"{early[1]:.3f} vs {none[0]:.3f} ± {none[1]:.3f} m, {gain:+.1%} lower"
            f"{', intervals overlap' if _overlap(early, none) else ''})."
        )
    logged = _by_fusion(rows, "logged_all_min_ade")
    if "early" in logged and "none" in logged:
        early, none = mean_interval(logged["early"]), mean_interval(logged["none"])
        met = early[0] <= none[0]
        lines.append(
            f"- Early fusion's logged minADE no worse than none's: **{'met' if met else 'missed'}**"
            f" ({early[0]:.3f} ± {early[1]:.3f} vs {none[0]:.3f} ± {none[1]:.3f} m"
            f"{', intervals overlap' if _overlap(early, none) else ''})."
        )
    return lines


def response_table(rows: list[dict[str, Any]]) -> list[str]:
    """The followers' response as a share of the truth, per fusion (or run), over seeds."""
    lines = ["| run | seeds | followers' response / truth |", "|---|---:|---:|"]
    for name, values in response_ratios(rows).items():
        mean, half = mean_interval(values)
        cell = f"{mean:.1%} ± {half:.1%}" if len(values) > 1 else f"{mean:.1%}"
        lines.append(f"| {name} | {len(values)} | {cell} |")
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
        acc_c, acc_n = cmp["top3_accuracy"], noncond["top3_accuracy"]
        fde_c, fde_n = cmp["top3_min_fde"], noncond["top3_min_fde"]
        verdicts.append(
            f"- Planning top-3 accuracy with cmp-early >= noncond: "
            f"**{'met' if acc_c[0] >= acc_n[0] else 'missed'}** ({acc_c[0]:.3f} ± {acc_c[1]:.3f}"
            f" vs {acc_n[0]:.3f} ± {acc_n[1]:.3f}; top-3 minFDE {fde_c[0]:.3f} ± {fde_c[1]:.3f}"
            f" vs {fde_n[0]:.3f} ± {fde_n[1]:.3f} m"
            f"{', intervals overlap' if _overlap(acc_c, acc_n) else ''})."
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
        "Followers' response as a share of the truth:",
        "",
        *response_table(rows),
        "",
        *_variants(out),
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
        f"Epochs trained (fixed; every network scored at its last state): {epochs}.",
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


def _variants(out: Path) -> list[str]:
    """The other fusions and the ablations of early (first seed), if the run made them."""
    table = out / "eval_variants" / "prediction.md"
    if not table.is_file():
        return []
    rows = json.loads((out / "eval_variants" / "prediction.json").read_text())
    return [
        "## Other fusions and ablations of early fusion (first seed)",
        "",
        "`late`, `early_late`: the other fusions; `early-av`: the plan in the AV frame "
        "(the paper's encoding); `early-no_offset`: no reaction head, the conditioned "
        "encoding decoded directly; `early-logged_only`: no counterfactual pairs; "
        "`early-plan_lr_1x`: the plan path at the scene's learning rate; `none` and "
        "`early`: the first seed's, for reference.",
        "",
        table.read_text().strip(),
        "",
        *response_table(rows),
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
