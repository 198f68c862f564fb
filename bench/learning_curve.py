"""The CMP network's learning curve on this machine: validation accuracy and reactivity
against CPU minutes, so that the next change to the network is judged by how fast it
learns here, not by its final loss.

    .venv/bin/python bench/learning_curve.py [--minutes 10] [--every 50] [train.py overrides...]

Trains ``python train.py model=cmp fusion=early`` (the headline command's settings; any
``train.py`` override after the flags, e.g. ``data.root=outputs/power/recovery/seed_1
data.prepare=null`` or ``model.decoder=displacement`` for an ablation) for ``--minutes`` of
wall time, and every ``--every`` steps measures on the validation split
(:class:`cpbp.training.reactivity.ReactivityMonitor`): the most likely mode's ADE beside
constant velocity's and the decaying acceleration along the own lane (the route decoder's
prior) on the same agents and steps, the followers' response against the world's, and the
plan-effect slope over every interacting agent. Prints one row per measurement with the
process's CPU minutes (all threads) and, last, the rows as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

from hydra import compose, initialize_config_dir

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cpbp.tasks import ensure_cache
from cpbp.training.reactivity import ReactivityMonitor
from cpbp.training.run import build

CONF = Path(__file__).resolve().parents[1] / "conf"
COLUMNS = (
    ("step", "step", "{:.0f}"),
    ("cpu_minutes", "CPU min", "{:.1f}"),
    ("val/ade_most_likely", "ADE (m)", "{:.3f}"),
    ("val/ade_constant_velocity", "constant velocity", "{:.3f}"),
    ("val/ade_prior", "decaying acceleration, lane", "{:.3f}"),
    ("val/follower_response_ratio", "followers' response", "{:.0%}"),
    ("val/plan_effect_slope", "plan-effect slope", "{:.2f}"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--every", type=int, default=50)
    args, overrides = parser.parse_known_args()
    with tempfile.TemporaryDirectory() as run, initialize_config_dir(str(CONF), version_base="1.3"):
        minutes = int(args.minutes * 60)
        cfg = compose(
            "train",
            overrides=[
                "model=cmp",
                "fusion=early",
                "trainer.max_epochs=1000",
                f"+trainer.max_time={{seconds: {minutes}}}",
                f"callbacks.reactivity.every_n_steps={args.every}",
                "logger.tensorboard=false",
                *overrides,
            ],
        )
        ensure_cache(cfg.data)
        trainer, module, data = build(cfg, Path(run))
        trainer.fit(module, datamodule=data)
    monitor = next(c for c in trainer.callbacks if isinstance(c, ReactivityMonitor))  # type: ignore[attr-defined]
    print("| " + " | ".join(name for _, name, _ in COLUMNS) + " |")
    print("|" + "---:|" * len(COLUMNS))
    for row in monitor.history:
        cells = [form.format(row[key]) if key in row else "-" for key, _, form in COLUMNS]
        print("| " + " | ".join(cells) + " |")
    print(json.dumps(monitor.history))


if __name__ == "__main__":
    main()
