"""Prediction metrics of trained CMP checkpoints on a split, as a table and a chart.

``python evaluate.py report=prediction 'report.checkpoints=[CKPT,...]'``

For each checkpoint (its fusion is read from the checkpoint): joint minADE and minFDE over
the valid agents of every window of the split, averaged over windows, with the plan the AV
actually drove (as the paper evaluates conditional prediction). Where the data has
counterfactual ground truth (``data.counterfactuals``: a synthetic world's), also under the
stored plans the AV did *not* take at its decision windows (what planning consumes), and both
for the interacting agents alone (:mod:`cpbp.data.counterfactual`). Checkpoints of the
same fusion (seeds) are summarised as mean and 95 % t-interval. Writes ``<out>/prediction.md``
(the table), ``<out>/prediction.json`` (every checkpoint's figures) and
``<out>/prediction.png`` (bars, like the paper's Fig. 4).
"""

from __future__ import annotations

import itertools
import json
import re
from collections import defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
import torch
from omegaconf import DictConfig

from cpbp.data import counterfactual
from cpbp.data.module import CacheDataModule, WindowBatches
from cpbp.evaluation.conditioning_pictures import draw_conditioning
from cpbp.models.baselines import baselines
from cpbp.models.checkpoint import load_network
from cpbp.models.cmp import CMP, Prediction
from cpbp.models.objectives import MISS_THRESHOLD_M, Targets, targets, window_metrics
from cpbp.models.reactivity import most_likely, plan_responses, plan_shuffle_gap
from cpbp.settings import check_common, settings_of
from cpbp.tasks import ensure_cache
from womd_tools.configs import check_ranges, within

matplotlib.use("Agg")
import matplotlib.pyplot as plt

# Student's t 97.5 % quantiles by degrees of freedom (the normal's beyond the table).
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}
SHUFFLE_BATCHES = 8  # the plan-shuffle gap over this many batches of the split
CALIBRATION_BINS = (0.0, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.01)
Predict = Callable[[dict[str, torch.Tensor], torch.Tensor | None], Prediction]
METRICS = (
    ("logged", "all"),
    ("logged", "interacting"),
    ("counterfactual", "all"),
    ("counterfactual", "interacting"),
)


@dataclass
class _Mean:
    """Sums of per-window metrics by group and name (NaN windows skipped)."""

    sums: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def add(self, group: str, metrics: dict[str, torch.Tensor]) -> None:
        for metric, values in metrics.items():
            self.sums[f"{group}_{metric}"] += float(values.nansum())
            self.counts[f"{group}_{metric}"] += int((~values.isnan()).sum())

    def result(self) -> dict[str, float]:
        return {k: self.sums[k] / self.counts[k] for k in self.sums if self.counts[k]} | {
            f"{k}_windows": self.counts[k] for k in self.counts if k.endswith("_ade")
        }


def mean_interval(values: list[float] | np.ndarray) -> tuple[float, float]:
    """Mean and the 95 % t-interval's half-width (0 for one value)."""
    a = np.asarray(values, dtype=float)
    if len(a) < 2:
        return float(a.mean()), 0.0
    return float(a.mean()), float(T_975.get(len(a) - 1, 1.96) * a.std(ddof=1) / np.sqrt(len(a)))


def _windows(data: CacheDataModule, split: str) -> WindowBatches:
    """The data module's windows of ``split`` (``test`` or ``val``)."""
    return data.test_set if split == "test" else data.val_set


def _masked(target: Targets, agents: torch.Tensor) -> Targets:
    """``target`` restricted to ``agents`` ``(B, N)``."""
    return Targets(target.displacement, target.valid & agents[..., None])


def calibration(probability: np.ndarray, hit: np.ndarray) -> list[dict[str, float]]:
    """The most likely mode's probability against how often it is the jointly best mode,
    by ``CALIBRATION_BINS``: a calibrated predictor's hit rate equals its probability."""
    out = []
    for low, high in itertools.pairwise(CALIBRATION_BINS):
        inside = (probability >= low) & (probability < high)
        if inside.any():
            out.append(
                {
                    "low": low,
                    "high": min(high, 1.0),
                    "windows": int(inside.sum()),
                    "probability": float(probability[inside].mean()),
                    "hit_rate": float(hit[inside].mean()),
                }
            )
    return out


@torch.no_grad()
def evaluate(
    label: str,
    predict: Predict,
    data: CacheDataModule,
    split: str = "test",
    cf: counterfactual.Counterfactuals | None = None,
    network: CMP | None = None,
) -> dict[str, Any]:
    """``predict``'s figures on ``split`` under the plan the AV took; with ``cf`` (the
    split's decision windows, rows of ``data``'s cache split) also at those windows under
    the plans not taken, for the interacting agents, and how its prediction moves between
    two plans (:mod:`cpbp.models.reactivity`); with ``network``, its plan-shuffle gap."""
    loader = data.test_dataloader() if split == "test" else data.val_dataloader()
    means = _Mean()
    probability, hit = [], []
    for batch in loader:
        metrics = window_metrics(predict(batch, None), targets(batch))
        means.add("logged_all", metrics)
        known = ~metrics["top_probability"].isnan()
        probability.append(metrics["top_probability"][known].numpy())
        hit.append(metrics["top_is_best"][known].numpy())
    row: dict[str, Any] = {"fusion": label}
    row["calibration"] = calibration(np.concatenate(probability), np.concatenate(hit))
    if network is not None:
        row["plan_shuffle_gap"] = (
            plan_shuffle_gap(network, itertools.islice(iter(loader), SHUFFLE_BATCHES))
            if network.fusion.uses_plan
            else 0.0
        )
    if cf is not None and len(cf):
        _counterfactual_metrics(predict, data, split, cf, means)
        source = _windows(data, split)
        windows = lambda rows: source[rows.tolist()]  # noqa: E731
        response, effect = plan_responses(most_likely(predict), windows, cf)
        if len(response):
            row["follower_gap_predicted_m"] = response.predicted_gap_m
            row["follower_gap_true_m"] = response.true_gap_m
            row["followers"] = len(response)
        if len(effect):
            row["plan_effect_slope"] = effect.slope
            row["plan_effect_agents"] = len(effect)
    return row | means.result()


def _counterfactual_metrics(
    predict: Predict,
    data: CacheDataModule,
    split: str,
    cf: counterfactual.Counterfactuals,
    means: _Mean,
) -> None:
    source = _windows(data, split)
    interacting = torch.from_numpy(cf.interacting()[:, 1:])
    size = data.batch_size
    for start in range(0, len(cf), size):
        part = slice(start, start + size)
        batch = source[cf.rows[part].tolist()]
        logged = targets(batch)
        agents = interacting[part]
        means.add(
            "logged_interacting", window_metrics(predict(batch, None), _masked(logged, agents))
        )
        current = batch["agent_history"][:, 1:, -1, None, :2].float()
        alive = batch["agent_history_valid"][:, 1:, -1, None].bool()
        for k in range(cf.plan.shape[1]):
            taken = torch.from_numpy(cf.chosen[part, k] | ~cf.plan_valid[part, k])
            if bool(taken.all()):
                continue
            prediction = predict(batch, torch.from_numpy(cf.plan[part, k]))
            valid = torch.from_numpy(cf.future_valid[part, k, 1:]) & alive & ~taken[:, None, None]
            target = Targets(torch.from_numpy(cf.future[part, k, 1:]) - current, valid)
            means.add("counterfactual_all", window_metrics(prediction, target))
            means.add(
                "counterfactual_interacting", window_metrics(prediction, _masked(target, agents))
            )


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per label (a fusion, a run or a baseline): every figure's mean over its runs and the
    95 % t-interval's half-width (0 for a single run)."""
    by_label: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_label[str(r["fusion"])].append(r)
    out = []
    for label, members in by_label.items():
        summary: dict[str, Any] = {"fusion": label, "runs": len(members)}
        summary["baseline"] = "checkpoint" not in members[0]
        keys = [k for k, v in members[0].items() if isinstance(v, int | float) and k != "runs"]
        for key in keys:
            summary[key], summary[f"{key}_ci"] = mean_interval(
                [float(m[key]) for m in members if key in m]
            )
        summary["calibration"] = calibration(
            *(
                np.repeat(
                    [b[field] for m in members for b in m["calibration"]],
                    [b["windows"] for m in members for b in m["calibration"]],
                )
                for field in ("probability", "hit_rate")
            )
        )
        out.append(summary)
    return out


COLUMNS = (
    ("ade", "ADE"),
    ("fde", "FDE"),
    ("min_ade", "joint minADE"),
    ("min_fde", "joint minFDE"),
    ("marginal_min_ade", "marginal minADE"),
    ("marginal_min_fde", "marginal minFDE"),
    ("miss_rate", "miss rate"),
    ("mode_spread", "modes' spread"),
)


def _cell(r: dict[str, Any], key: str, digits: int = 2) -> str:
    if key not in r:
        return "-"
    ci = f" ± {r[key + '_ci']:.{digits}f}" if r["runs"] > 1 else ""
    return f"{r[key]:.{digits}f}{ci}"


def report(rows: list[dict[str, Any]], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "prediction.json").write_text(json.dumps(rows, indent=1))
    summary = summarise(rows)
    present = [(f, a) for f, a in METRICS if f"{f}_{a}_ade" in summary[0]]
    lines = [
        "ADE / FDE: the most likely mode's, metres per agent and step (the final step). "
        "Joint minADE / minFDE: the best mode for all of a window's agents together; "
        "marginal: each agent's own best mode. Miss rate: agents whose marginal minFDE "
        f"exceeds {MISS_THRESHOLD_M:.0f} m. Modes' spread: mean distance between two modes' "
        "end points of an agent (0 for one mode).",
    ]
    for f, a in present:
        windows = summary[0][f"{f}_{a}_ade_windows"]
        lines += ["", f"**{f} futures, {a} agents** ({windows:.0f} windows or window-plans)", ""]
        lines.append("| prediction | runs | " + " | ".join(name for _, name in COLUMNS) + " |")
        lines.append("|---|---:|" + "---:|" * len(COLUMNS))
        for r in summary:
            cells = [_cell(r, f"{f}_{a}_{key}") for key, _ in COLUMNS]
            lines.append(f"| {r['fusion']} | {r['runs']} | " + " | ".join(cells) + " |")
    if "followers" in summary[0]:
        lines += [
            "",
            "How the prediction moves with the plan, at decision windows, between the slowest "
            "and the fastest stored plan: the AV's followers (3-40 m behind in its lane), how "
            "much farther they travel in 5 s, predicted against true; and every interacting "
            "agent's end-point change, the slope of predicted on true (1: the world's "
            "reaction, 0: none).",
            "",
            "| prediction | followers | predicted (m) | true (m) | response | interacting "
            "agents | plan-effect slope | plan-shuffle gap |",
            "|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in summary:
            true = r.get("follower_gap_true_m", float("nan"))
            ratio = r.get("follower_gap_predicted_m", float("nan")) / true if true else float("nan")
            lines.append(
                f"| {r['fusion']} | {r.get('followers', 0):.0f} | "
                f"{_cell(r, 'follower_gap_predicted_m')} | {_cell(r, 'follower_gap_true_m')} | "
                f"{ratio:.0%} | {r.get('plan_effect_agents', 0):.0f} | "
                f"{_cell(r, 'plan_effect_slope')} | {_cell(r, 'plan_shuffle_gap', 4)} |"
            )
        lines += [
            "",
            "Plan-shuffle gap: the test loss with every window given another window's plan "
            f"minus with its own ({SHUFFLE_BATCHES} batches).",
        ]
    lines += [
        "",
        "Calibration: the most likely mode's probability against how often it is the "
        "jointly best mode (logged futures, all agents).",
        "",
        "| prediction | probability bin | windows | mean probability | hit rate |",
        "|---|---|---:|---:|---:|",
    ]
    for r in summary:
        if r["baseline"]:
            continue
        for b in r["calibration"]:
            lines.append(
                f"| {r['fusion']} | {b['low']:.2f}-{b['high']:.2f} | {b['windows']} | "
                f"{b['probability']:.2f} | {b['hit_rate']:.2f} |"
            )
    if any(r["runs"] > 1 for r in summary):
        lines.append("Mean over the runs of each label ± the 95 % t-interval's half-width.")
    table = out / "prediction.md"
    table.write_text("\n".join(lines) + "\n")
    _chart(summary, present, out / "prediction.png")
    return table


def _chart(summary: list[dict[str, Any]], present: list[tuple[str, str]], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(4 + 2 * len(present), 3.4))
    names = [str(r["fusion"]) for r in summary]
    width = 0.8 / len(present)
    for ax, metric, title in zip(
        axes, ("ade", "min_ade"), ("ADE, most likely mode", "joint minADE"), strict=True
    ):
        for j, (f, a) in enumerate(present):
            key = f"{f}_{a}_{metric}"
            x = np.arange(len(names)) + (j - (len(present) - 1) / 2) * width
            ax.bar(
                x,
                [r.get(key, np.nan) for r in summary],
                width,
                yerr=[r.get(key + "_ci", 0.0) for r in summary],
                label=f"{f}, {a}",
            )
        ax.set_xticks(np.arange(len(names)), names, rotation=20, ha="right", fontsize=7)
        ax.set_title(f"{title} (m)")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=prediction``'s settings (conf/report/prediction.yaml)."""

    checkpoints: tuple[str, ...] = ()
    batch_size: int = within(1, 65_536, default=32)
    split: str = "test"
    group_by: str = "fusion"
    baselines: bool = True
    pictures: bool = True

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.split not in ("test", "val") or self.group_by not in ("fusion", "run"):
            raise ValueError(
                f"split must be test or val and group_by fusion or run, got {self.split!r}, "
                f"{self.group_by!r}"
            )


def prediction_report(cfg: DictConfig) -> Path:
    common = check_common(cfg)
    r = settings_of(Settings, cfg.report, "report")
    assert common.data is not None, "evaluate.py always has data"
    ensure_cache(cfg.data)
    data = CacheDataModule(
        cfg.data.root, cfg.data.config_hash, r.batch_size, 0, common.data.val_fraction, common.seed
    )
    data.setup()
    cf = split_counterfactuals(cfg.data, data, r.split)
    rows = []
    for checkpoint in map(Path, r.checkpoints):
        network = load_network(checkpoint)
        data.layout.require(**network.cfg.cache_requirements())
        label = run_label(checkpoint) if r.group_by == "run" else network.fusion.name
        row = evaluate(label, network, data, r.split, cf, network)
        rows.append(row | {"checkpoint": str(checkpoint)})
    if r.baselines:
        steps = data.layout.arrays["agent_future"].shape[1]
        spacing = data.layout.settings.maps.routes.spacing_m
        for name, predict in baselines(steps, data.layout.time_step_s, spacing).items():
            rows.append(evaluate(name, predict, data, r.split, cf))
    out = Path(cfg.out)
    table = report(rows, out)
    print(table.read_text(), end="")
    print(f"wrote {table} and {out / 'prediction.png'}")
    if cf is not None and len(cf) and r.pictures:
        first: dict[str, str] = {}
        for row in rows:
            if "checkpoint" in row:
                first.setdefault(str(row["fusion"]), str(row["checkpoint"]))
        networks = {label: load_network(c) for label, c in first.items()}
        source = _windows(data, r.split)
        picture = draw_conditioning(
            networks, cf, lambda rows: source[rows.tolist()], out / "conditioning.png"
        )
        print(f"wrote {picture}")
    return table


def run_label(checkpoint: Path) -> str:
    """A checkpoint's run: its run folder's name without a ``-seedN`` suffix
    (``train/early-av-seed1/checkpoints/last.ckpt`` -> ``early-av``)."""
    name = checkpoint.parent.parent.name
    return re.sub(r"-seed\d+$", "", name)


def split_counterfactuals(
    data_cfg: DictConfig, data: CacheDataModule, split: str
) -> counterfactual.Counterfactuals | None:
    """The split's counterfactuals (rows of its cache split), or None when the data has
    none (``data.counterfactuals: null``, e.g. real WOMD)."""
    path = data_cfg.get("counterfactuals")
    if path is None:
        return None
    source = _windows(data, split)
    cf = counterfactual.load(Path(path), Path(data_cfg.root), source.split.store)
    return cf.restricted_to(source.indices)
