"""Prep benchmark: read + decode rate beside the windows stage on one and two workers.

Run on demand::

    .venv/bin/python bench/prep.py [--shards 4] [--per-shard 25]

Builds shards from the real sample record (distinct scenario ids), then in one run: the
read + decode scenario rate, the windows stage (read + decode + windows + Parquet) on one
worker and on two, and bytes per window on disk.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.read import SAMPLES
from tests.shards import write_shards
from womd_tools.io import TFRecordReader
from womd_tools.jobs.config import compose
from womd_tools.jobs.runner import run_job
from womd_tools.scenario.reader import read_scenarios


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--shards", type=int, default=4)
    parser.add_argument("--per-shard", type=int, default=25)
    args = parser.parse_args()
    (sample,) = TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord")
    with tempfile.TemporaryDirectory() as tmp:
        inputs = Path(tmp) / "in"
        files = write_shards(inputs, sample.data, args.shards, args.per_shard)
        total = args.shards * args.per_shard

        start = time.perf_counter()
        decoded = sum(1 for f in files for r in read_scenarios(f) if r.scenario is not None)
        decode_rate = decoded / (time.perf_counter() - start)

        rates = {}
        sizes = {}
        for workers in (1, 2):
            out = Path(tmp) / f"out{workers}"
            settings = compose(
                [
                    f"input={inputs}",
                    f"out={out}",
                    "progress=false",
                    "executor=process",
                    f"executor.workers={workers}",
                ]
            )
            start = time.perf_counter()
            (summary,) = run_job(settings)
            rates[workers] = summary.windows / (time.perf_counter() - start)
            on_disk = sum(p.stat().st_size for p in (out / "windows").rglob("*.parquet"))
            sizes[workers] = on_disk / summary.windows
        windows_per_scenario = summary.windows / total
    print(f"{total} scenarios of the real sample in {args.shards} shards; one run")
    print(f"read + decode:            {decode_rate:8.1f} scenarios/s (one core)")
    for workers, rate in rates.items():
        scen = rate / windows_per_scenario
        print(
            f"windows stage, {workers} worker: {rate:8.1f} windows/s = {scen:6.1f} scenarios/s "
            f"({100 * scen / decode_rate:.0f} % of read + decode)"
        )
    print(f"bytes per window on disk (Parquet, zstd): {sizes[1]:.0f}")


if __name__ == "__main__":
    main()
