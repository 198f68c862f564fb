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
from cpbp.models.checkpoint import load_network
from cpbp.models.cmp import CMP
from cpbp.models.objectives import Targets, min_ade_fde, targets
from cpbp.models.reactivity import follower_response, most_likely, plan_shuffle_gap
from cpbp.settings import check_common, settings_of
from cpbp.tasks import ensure_cache
from womd_tools.configs import check_ranges, within

matplotlib.use("Agg")
import matplotlib.pyplot as plt

# Student's t 97.5 % quantiles by degrees of freedom (the normal's beyond the table).
T_975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}
SHUFFLE_BATCHES = 8  # the plan-shuffle gap over this many batches of the split
METRICS = (
    ("logged", "all"),
    ("logged", "interacting"),
    ("counterfactual", "all"),
    ("counterfactual", "interacting"),
)


@dataclass
class _Mean:
    """Sums of per-window minADE / minFDE (NaN windows skipped)."""

    sums: dict[str, float] = field(default_factory=lambda: defaultdict(float))
    counts: dict[str, int] = field(default_factory=lambda: defaultdict(int))

    def add(self, name: str, ade: torch.Tensor, fde: torch.Tensor) -> None:
        for metric, values in (("min_ade", ade), ("min_fde", fde)):
            self.sums[f"{name}_{metric}"] += float(values.nansum())
            self.counts[f"{name}_{metric}"] += int((~values.isnan()).sum())

    def result(self) -> dict[str, float]:
        return {k: self.sums[k] / self.counts[k] for k in self.sums if self.counts[k]} | {
            f"{k}_windows": self.counts[k] for k in self.counts if k.endswith("min_ade")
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


@torch.no_grad()
def evaluate(
    checkpoint: Path,
    data: CacheDataModule,
    split: str = "test",
    cf: counterfactual.Counterfactuals | None = None,
) -> dict[str, Any]:
    """The checkpoint's figures on ``split``; with ``cf`` (the split's decision windows,
    rows of ``data``'s cache split) also at those windows under the plans not taken and
    for the interacting agents."""
    network = load_network(checkpoint)
    data.layout.require(future_steps=network.cfg.future_steps, time_step_s=network.cfg.time_step_s)
    loader = data.test_dataloader() if split == "test" else data.val_dataloader()
    means = _Mean()
    for batch in loader:
        means.add("logged_all", *min_ade_fde(network(batch), targets(batch)))
    row: dict[str, Any] = {"checkpoint": str(checkpoint), "fusion": network.fusion.name}
    row["plan_shuffle_gap"] = (
        plan_shuffle_gap(network, itertools.islice(iter(loader), SHUFFLE_BATCHES))
        if network.fusion.uses_plan
        else 0.0
    )
    if cf is not None and len(cf):
        _counterfactual_metrics(network, data, split, cf, means)
        source = _windows(data, split)
        response = follower_response(most_likely(network), lambda rows: source[rows.tolist()], cf)
        if len(response):
            row["follower_gap_predicted_m"] = response.predicted_gap_m
            row["follower_gap_true_m"] = response.true_gap_m
            row["followers"] = len(response)
    return row | means.result()


def _counterfactual_metrics(
    network: CMP,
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
        means.add("logged_interacting", *min_ade_fde(network(batch), _masked(logged, agents)))
        current = batch["agent_history"][:, 1:, -1, None, :2].float()
        alive = batch["agent_history_valid"][:, 1:, -1, None].bool()
        for k in range(cf.plan.shape[1]):
            taken = torch.from_numpy(cf.chosen[part, k] | ~cf.plan_valid[part, k])
            if bool(taken.all()):
                continue
            plan = torch.from_numpy(cf.plan[part, k])
            prediction = network(batch, plan)
            valid = torch.from_numpy(cf.future_valid[part, k, 1:]) & alive & ~taken[:, None, None]
            target = Targets(torch.from_numpy(cf.future[part, k, 1:]) - current, valid)
            means.add("counterfactual_all", *min_ade_fde(prediction, target))
            means.add(
                "counterfactual_interacting", *min_ade_fde(prediction, _masked(target, agents))
            )


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per fusion: every figure's mean over its checkpoints and the 95 % t-interval's
    half-width (0 for a single checkpoint)."""
    by_fusion: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        by_fusion[str(r["fusion"])].append(r)
    out = []
    for fusion, members in by_fusion.items():
        summary: dict[str, Any] = {"fusion": fusion, "runs": len(members)}
        keys = [
            k
            for k in members[0]
            if k.endswith(("min_ade", "min_fde", "windows"))
            or k.startswith(("follower", "plan_shuffle"))
        ]
        for key in keys:
            summary[key], summary[f"{key}_ci"] = mean_interval(
                [float(m[key]) for m in members if key in m]
            )
        out.append(summary)
    return out


def report(rows: list[dict[str, Any]], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    (out / "prediction.json").write_text(json.dumps(rows, indent=1))
    summary = summarise(rows)
    present = [(f, a) for f, a in METRICS if f"{f}_{a}_min_ade" in summary[0]]
    header = "| fusion | runs |" + "".join(
        f" {f} minADE, {a} (m) | {f} minFDE, {a} (m) |" for f, a in present
    )
    lines = [header, "|---|---:|" + "---:|---:|" * len(present)]
    for r in summary:
        cells = []
        for f, a in present:
            for metric in ("min_ade", "min_fde"):
                key = f"{f}_{a}_{metric}"
                ci = f" ± {r[key + '_ci']:.3f}" if r["runs"] > 1 else ""
                cells.append(f"{r[key]:.3f}{ci}")
        lines.append(f"| {r['fusion']} | {r['runs']} | " + " | ".join(cells) + " |")
    counts = ", ".join(f"{f} {a}: {summary[0][f'{f}_{a}_min_ade_windows']:.0f}" for f, a in present)
    lines += ["", f"Windows (or window-plans) scored: {counts}."]
    if "followers" in summary[0]:
        lines += [
            "",
            "The AV's followers (3-40 m behind in its lane) under the fastest vs the slowest "
            "stored plan of a decision window: how much farther they travel in 5 s.",
            "",
            "| fusion | followers | predicted (m) | true (m) | plan-shuffle gap |",
            "|---|---:|---:|---:|---:|",
        ]
        for r in summary:
            lines.append(
                f"| {r['fusion']} | {r.get('followers', 0):.0f} | "
                f"{r.get('follower_gap_predicted_m', float('nan')):.2f} | "
                f"{r.get('follower_gap_true_m', float('nan')):.2f} | "
                f"{r.get('plan_shuffle_gap', float('nan')):+.4f} |"
            )
        lines += [
            "",
            "Plan-shuffle gap: the test loss with every window given another window's plan "
            f"minus with its own ({SHUFFLE_BATCHES} batches).",
        ]
    if any(r["runs"] > 1 for r in summary):
        lines.append("Mean over the runs of each fusion ± the 95 % t-interval's half-width.")
    table = out / "prediction.md"
    table.write_text("\n".join(lines) + "\n")
    _chart(summary, present, out / "prediction.png")
    return table


def _chart(summary: list[dict[str, Any]], present: list[tuple[str, str]], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(4 + 2 * len(present), 3.4))
    names = [str(r["fusion"]) for r in summary]
    width = 0.8 / len(present)
    for ax, metric, title in zip(axes, ("min_ade", "min_fde"), ("minADE", "minFDE"), strict=True):
        for j, (f, a) in enumerate(present):
            key = f"{f}_{a}_{metric}"
            x = np.arange(len(names)) + (j - (len(present) - 1) / 2) * width
            ax.bar(
                x,
                [r[key] for r in summary],
                width,
                yerr=[r[key + "_ci"] for r in summary],
                label=f"{f}, {a}",
            )
        ax.set_xticks(np.arange(len(names)), names)
        ax.set_title(f"{title} (m), joint, K modes")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=prediction``'s settings (conf/report/prediction.yaml)."""

    batch_size: int = within(1, 65_536, default=32)
    split: str = "test"
    group_by: str = "fusion"

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.split not in ("test", "val") or self.group_by not in ("fusion", "run"):
            raise ValueError(
                f"split must be test or val and group_by fusion or run, got {self.split!r}, "
                f"{self.group_by!r}"
            )


def prediction_report(cfg: DictConfig) -> Path:
    check_common(cfg)
    settings_of(Settings, cfg.report, "report")
    ensure_cache(cfg.data)
    r = cfg.report
    data = CacheDataModule(
        cfg.data.root, cfg.data.config_hash, r.batch_size, 0, cfg.data.val_fraction, cfg.seed
    )
    data.setup()
    cf = split_counterfactuals(cfg.data, data, r.split)
    rows = [evaluate(Path(c), data, r.split, cf) for c in r.checkpoints]
    if r.get("group_by", "fusion") == "run":
        for row in rows:
            row["fusion"] = run_label(Path(row["checkpoint"]))
    out = Path(cfg.out)
    table = report(rows, out)
    print(table.read_text(), end="")
    print(f"wrote {table} and {out / 'prediction.png'}")
    if cf is not None and len(cf) and r.get("pictures", True):
        first: dict[str, str] = {}
        for row in rows:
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
