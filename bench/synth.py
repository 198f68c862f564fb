"""Synthetic world benchmark: scenarios/s for 20 s scenarios, per layout and on two workers.

Run on demand::

    .venv/bin/python bench/synth.py [--per-layout 3] [--total 200]

In one run: the simulation alone per layout (one core), then ``womd-prep synth`` end to end
(simulation + protos + TFRecords) for ``--total`` scenarios on a process pool of two.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from womd_tools.jobs.synth_job import compose_synth, run_synth
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--per-layout", type=int, default=3)
    parser.add_argument("--total", type=int, default=200)
    args = parser.parse_args()
    cfg = WorldConfig(duration_s=20.0)
    print(f"20 s scenarios ({cfg.num_steps} steps), one run")
    for layout in LAYOUTS:
        start = time.perf_counter()
        for i in range(args.per_layout):
            simulate(i, "bench", layout, 0, cfg)
        rate = args.per_layout / (time.perf_counter() - start)
        print(f"simulate, {layout:12s} one core: {rate:6.2f} scenarios/s")
    with tempfile.TemporaryDirectory() as tmp:
        settings = compose_synth(
            [
                f"out={tmp}",
                f"num_scenarios={args.total}",
                "scenarios_per_shard=10",
                "executor=process",
                "executor.workers=2",
                "progress=false",
            ]
        )
        start = time.perf_counter()
        run_synth(settings)
        seconds = time.perf_counter() - start
        size = sum(p.stat().st_size for p in Path(tmp).glob("synthetic.tfrecord-*"))
    print(
        f"womd-prep synth, {args.total} scenarios, 2 workers: {seconds:.0f} s "
        f"({args.total / seconds:.2f} scenarios/s), {size / args.total / 1e6:.2f} MB/scenario"
    )


if __name__ == "__main__":
    main()
