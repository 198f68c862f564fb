"""The evaluation at power's report: ``python -m cpbp.evaluation.power ROOT``.

Reads what ``python study.py study=power`` left in ``ROOT`` (its ``study.root``): each
seed's planning figures (``planning/seedS`` and, with the CMP networks,
``planning_cmp/seedS``: ``planning.json`` and ``counts.json``), the recovery report
(``eval/recovery/recovery.json``), the closed-loop reports (``closed_loop``,
``closed_loop_cmp``) and the wall times. Writes ``ROOT/report.md`` and ``ROOT/top3.png``:
every prediction and ranker's top-3 accuracy and minFDE over seeds (Table 2; by prediction
with max-ent, Fig. 8; by ranker, Fig. 9), the planted cost as the ceiling, conditional
prediction against the others and the NN classifier against max-ent IRL per seed, the
recovery stages against their targets, and the closed-loop tables. Intervals over seeds
are 95 % t-intervals (``mean ± half-width``); each seed's own are scenario-bootstrap
intervals.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import matplotlib

from cpbp.evaluation.prediction import mean_interval

matplotlib.use("Agg")
import matplotlib.pyplot as plt

RECOVERY_TARGETS = {"a": 0.98, "b": 0.95, "c": 0.9}  # issue 13's cosine targets
PREDICTIONS = ("oracle", "cmp", "noncond", "ctrv")  # the planning rows' predictions


def _seeds(root: Path) -> dict[int, dict[str, Any]]:
    """Per seed its planning rows and window counts: the rows of every planning report of
    the seed (``planning/seedS``: no network; ``planning_cmp/seedS``: the CMP networks'),
    which scored the same test windows."""
    out: dict[int, dict[str, Any]] = {}
    for folder in sorted(root.glob("planning*/seed*")):
        if not (folder / "planning.json").is_file():
            continue
        seed = out.setdefault(int(folder.name[4:]), {"rows": {}, "counts": None})
        counts = json.loads((folder / "counts.json").read_text())
        if seed["counts"] not in (None, counts):
            raise SystemExit(
                f"{folder}: scored {counts}, where the seed's other planning report scored "
                f"{seed['counts']}: not the same windows"
            )
        seed["counts"] = counts
        seed["rows"] |= json.loads((folder / "planning.json").read_text())
    return out


def _cell(values: list[float], scale: float = 100.0, digits: int = 1) -> str:
    mean, half = mean_interval(values)
    return f"{scale * mean:.{digits}f} ± {scale * half:.{digits}f}"


def planning_tables(seeds: dict[int, dict[str, Any]]) -> list[str]:
    """Every row's top-3 accuracy and minFDE over seeds, and each seed's accuracy."""
    names = list(next(iter(seeds.values()))["rows"])
    order = sorted(seeds)
    lines = [
        "| prediction / ranker | top-3 accuracy (%) | "
        + " | ".join(f"seed {s} [95 %]" for s in order)
        + " | top-3 minFDE (m) |",
        "|---|---:|" + "---:|" * len(order) + "---:|",
    ]
    for name in names:
        rows = [seeds[s]["rows"][name] for s in order]
        per_seed = " | ".join(
            f"{100 * r['top3_accuracy']:.1f} [{100 * r['top3_accuracy_low']:.1f}, "
            f"{100 * r['top3_accuracy_high']:.1f}]"
            for r in rows
        )
        lines.append(
            f"| {name} | {_cell([r['top3_accuracy'] for r in rows])} | {per_seed} | "
            f"{_cell([r['top3_min_fde'] for r in rows], 1.0, 2)} |"
        )
    return lines


def gap_lines(seeds: dict[int, dict[str, Any]], first: str, second: str) -> list[str]:
    """Row ``first``'s top-3 accuracy minus row ``second``'s, per seed and over seeds, with
    a verdict: real when the t-interval over seeds excludes zero."""
    rows = [seeds[s]["rows"] for s in sorted(seeds)]
    if not all(first in r and second in r for r in rows):
        return []
    gap = [r[first]["top3_accuracy"] - r[second]["top3_accuracy"] for r in rows]
    apart = [
        r[first]["top3_accuracy_low"] > r[second]["top3_accuracy_high"]
        or r[second]["top3_accuracy_low"] > r[first]["top3_accuracy_high"]
        for r in rows
    ]
    mean, half = mean_interval(gap)
    real = abs(mean) > half and len(gap) > 1
    return [
        f"- {first} minus {second}, top-3 accuracy: {100 * mean:+.1f} ± {100 * half:.1f} "
        f"points over {len(gap)} seeds (by seed "
        + ", ".join(f"{100 * g:+.1f}" for g in gap)
        + f"); the seeds' own intervals are apart on {sum(apart)} of {len(apart)}. "
        f"The gap is **{'real' if real else 'not told apart from zero'}** at this size."
    ]


def nn_against_irl(seeds: dict[int, dict[str, Any]], prediction: str) -> list[str]:
    """The NN classifier's top-3 accuracy against max-ent's and the planted ceiling."""
    keys = [f"{prediction}/{n}" for n in ("NN classifier", "maxent", "planted")]
    if not all(k in seeds[s]["rows"] for s in seeds for k in keys):
        return []
    nn, irl, planted = ([seeds[s]["rows"][k]["top3_accuracy"] for s in sorted(seeds)] for k in keys)
    return [
        *gap_lines(seeds, keys[0], keys[1]),
        f"- The planted cost, what the world's AV drew from, with {prediction} predictions: "
        f"{_cell(planted)} %; max-ent {_cell(irl)} %, the NN classifier {_cell(nn)} %.",
    ]


def recovery_lines(path: Path) -> list[str]:
    """Per stage the cosine over seeds against its target, and every sign."""
    if not path.is_file():
        return []
    by_stage: dict[str, list[dict[str, Any]]] = {}
    for results in json.loads(path.read_text()).values():
        for r in results:
            by_stage.setdefault(r["stage"], []).append(r)
    lines = [
        "| stage | seeds | decisions fitted (mean) | cosine mean ± half-width | lowest | target "
        "| met on every seed | all signs right | top-3 learned | top-3 planted | label = draw |",
        "|---|---:|---:|---:|---:|---:|---|---|---:|---:|---:|",
    ]
    for stage, rs in sorted(by_stage.items()):
        cosines = [r["cosine"] for r in rs]
        target = RECOVERY_TARGETS.get(stage, float("nan"))
        draw = [r["extra"]["label_is_draw"] for r in rs if "label_is_draw" in r["extra"]]
        lines.append(
            f"| {stage} | {len(rs)} | {sum(r['fit_decisions'] for r in rs) / len(rs):.0f} | "
            f"{_cell(cosines, 1.0, 3)} | {min(cosines):.3f} | ≥ {target} | "
            f"{'yes' if min(cosines) >= target else 'no'} | "
            f"{sum(r['signs_right'] for r in rs)} of {len(rs)} | "
            f"{_cell([r['top3_learned'] for r in rs])} % | "
            f"{_cell([r['top3_planted'] for r in rs])} % | "
            f"{_cell(draw) + ' %' if draw else '-'} |"
        )
    return lines


def _closed_loop(path: Path, title: str) -> list[str]:
    """A closed-loop report's tables, as it wrote them."""
    if not path.is_file():
        return []
    body = path.read_text().strip().splitlines()
    return [f"## {title}", "", *[line for line in body if not line.startswith("# ")], ""]


def _chart(path: Path, seeds: dict[int, dict[str, Any]]) -> None:
    """Top-3 accuracy per row, mean over seeds with its interval."""
    names = list(next(iter(seeds.values()))["rows"])
    stats = [
        mean_interval([seeds[s]["rows"][n]["top3_accuracy"] for s in sorted(seeds)]) for n in names
    ]
    fig, ax = plt.subplots(figsize=(8, 0.35 * len(names) + 1.2))
    ax.barh(
        range(len(names)),
        [100 * m for m, _ in stats],
        xerr=[100 * h for _, h in stats],
        color=["#c44e52" if n.endswith("/planted") else "#4c72b0" for n in names],
    )
    ax.set_yticks(range(len(names)), names)
    ax.invert_yaxis()
    ax.set_xlabel(f"top-3 accuracy (%), test decision windows, {len(seeds)} seeds")
    ax.set_title("planning at power (red: the planted cost)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(root: Path) -> Path:
    seeds = _seeds(root)
    if not seeds:
        raise SystemExit(f"{root}: no planning/seed*/planning.json; run study=power first")
    counts = " ".join(
        f"seed {s}: {v['counts']['irl_windows']} IRL / {v['counts']['test_windows']} test;"
        for s, v in sorted(seeds.items())
    )
    times_file = root / "times.tsv"
    times = (
        [t.split("\t") for t in times_file.read_text().splitlines()] if times_file.is_file() else []
    )
    _chart(root / "top3.png", seeds)
    lines = [
        f"# Evaluation at power: {root}",
        "",
        f"Decision windows per seed ({counts.rstrip(';')}).",
        "",
        "## Planning: every prediction and ranker (Table 2; Fig. 8 is max-ent by "
        "prediction, Fig. 9 the rankers with one prediction)",
        "",
        *planning_tables(seeds),
        "",
        "![top-3 accuracy](top3.png)",
        "",
        "## Conditional prediction against the others, with max-ent IRL (Fig. 8)",
        "",
        *gap_lines(seeds, "cmp/maxent", "noncond/maxent"),
        *gap_lines(seeds, "cmp/maxent", "ctrv/maxent"),
        *gap_lines(seeds, "oracle/maxent", "cmp/maxent"),
        "",
        "## Max-ent IRL against the other costs, with each prediction (Fig. 9)",
        "",
        *[
            line
            for p in PREDICTIONS
            for other in ("maxmargin", "manual")
            for line in gap_lines(seeds, f"{p}/maxent", f"{p}/{other}")
        ],
        "",
        "## The NN classifier against max-ent IRL",
        "",
        *[line for p in PREDICTIONS for line in nn_against_irl(seeds, p)],
        "",
        "## Recovery of the planted cost",
        "",
        *recovery_lines(root / "eval" / "recovery" / "recovery.json"),
        "",
        *_closed_loop(root / "closed_loop" / "closed_loop.md", "Closed loop"),
        *_closed_loop(
            root / "closed_loop_cmp" / "closed_loop.md",
            "Closed loop: the CMP rows (the same starts, the same reference)",
        ),
        "## Runs",
        "",
        "| step | wall time (s) |",
        "|---|---:|",
        *[f"| {name} | {t} |" for name, t in times],
        "",
    ]
    report = root / "report.md"
    report.write_text("\n".join(lines))
    return report


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1:
        print("usage: python -m cpbp.evaluation.power ROOT", file=sys.stderr)
        return 2
    print(write_report(Path(args[0])).read_text(), end="")
    return 0


if __name__ == "__main__":
    sys.exit(main())
