"""Prediction metrics of trained CMP checkpoints on a test split, as a table and a chart.

``python -m cpbp.evaluate --data outputs/synth_small --out outputs/eval CKPT [CKPT...]``

For each checkpoint (its fusion is read from the checkpoint's hyperparameters): joint
minADE and minFDE over the valid agents of every window of the split, averaged over
windows, with the plan the AV actually drove (as the paper evaluates conditional prediction).
Writes ``<out>/prediction.md`` (a table) and ``<out>/prediction.png`` (bars, like the
paper's Fig. 4).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import torch

from cpbp.data.module import CacheDataModule
from cpbp.models.objectives import min_ade_fde, targets
from cpbp.training.cmp_module import CMPModule

matplotlib.use("Agg")
import matplotlib.pyplot as plt


@torch.no_grad()
def evaluate(checkpoint: Path, data: CacheDataModule, split: str = "test") -> dict[str, float]:
    module = CMPModule.load_from_checkpoint(checkpoint, map_location="cpu", weights_only=True)
    module.eval()
    loader = data.test_dataloader() if split == "test" else data.val_dataloader()
    ade_sum = fde_sum = 0.0
    ade_n = fde_n = 0
    for batch in loader:
        ade, fde = min_ade_fde(module(batch), targets(batch))
        ade_sum += float(ade.nansum())
        fde_sum += float(fde.nansum())
        ade_n += int((~ade.isnan()).sum())
        fde_n += int((~fde.isnan()).sum())
    return {
        "fusion": module.hparams["model"]["fusion"],
        "windows": ade_n,
        "min_ade": ade_sum / max(ade_n, 1),
        "min_fde": fde_sum / max(fde_n, 1),
    }


def report(rows: list[dict[str, float]], out: Path) -> Path:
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("checkpoints", nargs="+", type=Path)
    parser.add_argument(
        "--data", default="outputs/synth_small", help="womd-prep output with a cache"
    )
    parser.add_argument("--config-hash", default=None)
    parser.add_argument("--split", choices=("test", "val"), default="test")
    parser.add_argument("--out", type=Path, default=Path("outputs/eval"))
    parser.add_argument("--batch-size", type=int, default=32)
    args = parser.parse_args(argv)
    data = CacheDataModule(args.data, args.config_hash, batch_size=args.batch_size)
    data.setup()
    rows = [evaluate(c, data, args.split) for c in args.checkpoints]
    table = report(rows, args.out)
    print(table.read_text(), end="")
    print(f"wrote {table} and {args.out / 'prediction.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
