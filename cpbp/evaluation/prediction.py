"""Prediction metrics of trained CMP checkpoints on a split, as a table and a chart.

``python evaluate.py report=prediction 'report.checkpoints=[CKPT,...]'``

For each checkpoint (its fusion is read from the checkpoint): joint minADE and minFDE over
the valid agents of every window of the split, averaged over windows, with the plan the AV
actually drove (as the paper evaluates conditional prediction). Writes
``<out>/prediction.md`` (a table) and ``<out>/prediction.png`` (bars, like the paper's Fig. 4).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import torch
from omegaconf import DictConfig

from cpbp.data.module import CacheDataModule
from cpbp.models.checkpoint import load_network
from cpbp.models.objectives import min_ade_fde, targets
from cpbp.training.run import ensure_cache

matplotlib.use("Agg")
import matplotlib.pyplot as plt


@torch.no_grad()
def evaluate(checkpoint: Path, data: CacheDataModule, split: str = "test") -> dict[str, Any]:
    network = load_network(checkpoint)
    data.layout.require(future_steps=network.cfg.future_steps, time_step_s=network.cfg.time_step_s)
    loader = data.test_dataloader() if split == "test" else data.val_dataloader()
    ade_sum = fde_sum = 0.0
    ade_n = fde_n = 0
    for batch in loader:
        ade, fde = min_ade_fde(network(batch), targets(batch))
        ade_sum += float(ade.nansum())
        fde_sum += float(fde.nansum())
        ade_n += int((~ade.isnan()).sum())
        fde_n += int((~fde.isnan()).sum())
    return {
        "fusion": network.fusion.name,
        "windows": ade_n,
        "min_ade": ade_sum / max(ade_n, 1),
        "min_fde": fde_sum / max(fde_n, 1),
    }


def report(rows: list[dict[str, Any]], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    lines = ["| fusion | windows | minADE (m) | minFDE (m) |", "|---|---:|---:|---:|"]
    for r in rows:
        lines.append(
            f"| {r['fusion']} | {r['windows']} | {r['min_ade']:.3f} | {r['min_fde']:.3f} |"
        )
    table = out / "prediction.md"
    table.write_text("\n".join(lines) + "\n")
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    names = [str(r["fusion"]) for r in rows]
    for ax, key, title in zip(axes, ("min_ade", "min_fde"), ("minADE", "minFDE"), strict=True):
        ax.bar(names, [r[key] for r in rows], color="#3b6ea8")
        ax.set_title(f"{title} (m), joint, K modes")
        for i, r in enumerate(rows):
            ax.annotate(f"{r[key]:.2f}", (i, r[key]), ha="center", va="bottom", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "prediction.png", dpi=110)
    plt.close(fig)
    return table


def prediction_report(cfg: DictConfig) -> Path:
    ensure_cache(cfg.data)
    r = cfg.report
    data = CacheDataModule(
        cfg.data.root, cfg.data.config_hash, r.batch_size, 0, cfg.data.val_fraction, cfg.seed
    )
    data.setup()
    rows = [evaluate(Path(c), data, r.split) for c in r.checkpoints]
    out = Path(cfg.out)
    table = report(rows, out)
    print(table.read_text(), end="")
    print(f"wrote {table} and {out / 'prediction.png'}")
    return table
