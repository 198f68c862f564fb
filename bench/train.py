"""Training throughput: the loader against a CMP training step, and inference for planning
(the paper's Table 3).

Run on demand (prepares ``womd-prep job=synth_small`` first if ``--data`` holds no cache)::

    .venv/bin/python bench/train.py [--data outputs/synth_small] [--num-workers 0 2]
        [--plans 30]

In one run, with the paper's network (D = 256) on this CPU:

- the DataModule's windows/s with each ``--num-workers`` (0: the main process), over whole
  epochs, batch 32;
- training samples/s (forward, backward, Adam step; batch 32) and the loader's headroom
  (its rate over the step's);
- inference for one window: non-conditional (``fusion=none``), ``--plans`` plans one at a
  time, and the same plans as one batch (scene encoded once), median of repeats.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cpbp.data.cache import CacheError, CacheSplit, cache_dir
from cpbp.data.module import CacheDataModule
from cpbp.models.cmp import CMP, CMPConfig
from cpbp.models.objectives import loss, training_targets


def _median_ms(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1000 * statistics.median(times)


def _loader_rate(data: str, num_workers: int, seconds: float = 3.0) -> float:
    """Windows/s of whole training epochs (the first epoch's worker start-up included)."""
    module = CacheDataModule(data, batch_size=32, num_workers=num_workers)
    module.setup()
    loader = module.train_dataloader()
    start, windows = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        for batch in loader:
            windows += int(batch["agent_history"].shape[0])
    return windows / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--data", default="outputs/synth_small")
    parser.add_argument("--num-workers", type=int, nargs="+", default=[0, 2])
    parser.add_argument("--plans", type=int, default=30)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    torch.manual_seed(0)
    try:
        cache_dir(args.data)
    except CacheError:
        from womd_tools.jobs.prepare import prepare

        # The job writes its card into the repository; a bench writes it beside its data.
        prepare(
            [
                f"out={args.data}",
                "job=synth_small",
                f"card.dir={args.data}/data_cards",
                "progress=false",
            ]
        )

    loader_rates = {n: _loader_rate(args.data, n) for n in args.num_workers}
    data = CacheDataModule(args.data, batch_size=32)
    data.setup()
    net = CMP(CMPConfig(fusion="early"))
    optimizer = torch.optim.Adam(net.parameters(), lr=2e-4)
    batch = next(iter(data.train_dataloader()))
    target = training_targets(net.cfg, batch)

    def train_step() -> None:
        total, _ = loss(net(batch), target)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()

    train_ms = _median_ms(train_step, args.repeats)
    train_rate = batch["agent_history"].shape[0] / (train_ms / 1000)

    split = CacheSplit(cache_dir(args.data), "train")
    window = split.batch([0])
    plans = split.batch(np.arange(args.plans) % len(split))["plan_target"]
    none = CMP(CMPConfig(fusion="none")).eval()
    net.eval()
    with torch.no_grad():
        t_none = _median_ms(lambda: none(window), args.repeats)
        t_single = _median_ms(lambda: net.predict_plans(window, plans, batched=False), args.repeats)
        t_batch = _median_ms(lambda: net.predict_plans(window, plans, batched=True), args.repeats)

    print(f"cache {args.data}: {len(split)} train windows; torch threads {torch.get_num_threads()}")
    for n, rate in loader_rates.items():
        print(f"DataModule, num_workers={n}:         {rate:9.1f} windows/s")
    best = max(loader_rates.values())
    print(
        f"training (batch 32, D=256):        {train_rate:9.1f} samples/s "
        f"(the fastest loader is {best / train_rate:.0f}x faster)"
    )
    print(f"inference, non-conditional:        {t_none:9.1f} ms")
    print(f"inference, {args.plans} plans one at a time: {t_single:9.1f} ms")
    print(
        f"inference, {args.plans} plans as a batch:    {t_batch:9.1f} ms "
        f"({t_single / t_batch:.1f}x faster)"
    )


if __name__ == "__main__":
    main()
