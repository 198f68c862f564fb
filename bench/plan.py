"""Planning benchmark: an IRL iteration over 64 windows, and a whole planning step.

Run on demand (needs a prepared cache and an early-fusion CMP checkpoint)::

    .venv/bin/python bench/plan.py --data outputs/fusion_experiment \\
        --cmp outputs/fusion_experiment/train/early/checkpoints/last.ckpt

- one IRL iteration (forward, backward, Adam step) over a batch of 64 windows of cached
  features (30 proposals each), median of 200;
- a planning step for one window: proposal generation + batched CMP predictions of all 30
  proposals + features + scoring, p50 and p95 over the test windows.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.planning.irl import MaxEntIRL
from cpbp.planning.planner import Planner
from cpbp.planning.predictors import CMPPredictor


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", default="outputs/fusion_experiment")
    parser.add_argument("--cmp", type=Path, required=True)
    parser.add_argument("--windows", type=int, default=60)
    args = parser.parse_args()
    torch.manual_seed(0)
    module = MaxEntIRL()
    optimizer = torch.optim.Adam(module.parameters(), lr=1e-2, weight_decay=1e-2)
    features = torch.rand(64, 30, 7)
    valid = torch.ones(64, 30, dtype=torch.bool)
    label = torch.randint(0, 30, (64,))
    times = []
    for _ in range(200):
        start = time.perf_counter()
        loss, _ = module._nll([features, valid, label, torch.zeros(64, 30)])
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        times.append(time.perf_counter() - start)
    irl_ms = 1000 * float(np.median(times))

    planner = Planner(np.ones(7), CMPPredictor(args.cmp))
    split = CacheSplit(cache_dir(args.data), "test")
    steps, parts = [], {}
    planner.plan(split.batch([0]))  # warm-up
    for i in range(min(args.windows, len(split))):
        window = split.batch([i])
        start = time.perf_counter()
        plan = planner.plan(window)
        steps.append(time.perf_counter() - start)
        for name, seconds in plan.seconds.items():
            parts.setdefault(name, []).append(seconds)
    p50, p95 = (1000 * float(np.percentile(steps, q)) for q in (50, 95))
    print(f"torch threads {torch.get_num_threads()}; {len(steps)} test windows of {args.data}")
    print(f"IRL iteration, 64 windows x 30 proposals: {irl_ms:8.2f} ms (median of 200)")
    print(f"planning step, 30 proposals:             p50 {p50:6.1f} ms, p95 {p95:6.1f} ms")
    for name, values in parts.items():
        print(f"  {name:38s} p50 {1000 * float(np.median(values)):6.1f} ms")


if __name__ == "__main__":
    main()
