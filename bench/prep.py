"""Prep benchmark: the stage jobs beside the read + decode rate, and bytes per window.

Run on demand::

    .venv/bin/python bench/prep.py [--shards 4] [--per-shard 25]

Builds shards from the real sample record (distinct scenario ids), then in one run:

- read + decode, one core (the floor every stage stands on);
- the windows stage alone, one core (sequential executor);
- the full prep (windows + maps + cache), one core and on a process pool of two;
- bytes per window: windows and maps Parquet, the cache's ``.npy`` arrays, and the same
  cache arrays as one uncompressed ``.npz`` per window (what research code commonly writes).
"""

from __future__ import annotations

import argparse
import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.read import SAMPLES
from tests.shards import write_shards
from womd_tools.cache.store import CacheSplit, cache_dir
from womd_tools.io import TFRecordReader
from womd_tools.io.atomic import dictionary_columns
from womd_tools.jobs.compose import compose
from womd_tools.jobs.runner import run_job
from womd_tools.scenario.reader import read_scenarios

FULL_PREP = "+stages=[windows,maps,cache]"


def _run(inputs: Path, out: Path, *extra: str) -> tuple[int, float, float]:
    """Windows, wall seconds and this process's CPU seconds of one job."""
    settings = compose([f"input={inputs}", f"out={out}", "progress=false", *extra])
    start, cpu = time.perf_counter(), time.process_time()
    summaries = run_job(settings)
    return summaries[0].windows, time.perf_counter() - start, time.process_time() - cpu


def _bytes(folder: Path, pattern: str) -> int:
    return sum(p.stat().st_size for p in folder.rglob(pattern))


def _npz_bytes_per_window(out: Path) -> float:
    """Each window's cache arrays, as readers get them (routes unpacked), as one
    uncompressed ``.npz`` (``np.savez``), averaged: what research code commonly writes."""
    folder = cache_dir(out)
    total, count = 0, 0
    for split in ("train", "val", "test"):
        windows = CacheSplit(folder, split)
        for i in range(len(windows)):
            buffer = io.BytesIO()
            np.savez(buffer, **windows.window(i))
            total += buffer.tell()
            count += 1
    return total / count


def _single_scenario_parquet_bytes(out: Path, table: str) -> float:
    """Bytes per window when a file holds one scenario's windows only, so that no
    cross-scenario repetition flatters zstd; the file's fixed footer (schema and metadata,
    the same for any row count) is subtracted."""
    first = next((out / table).rglob("*.parquet"))
    rows = pq.read_table(first)
    one = rows.filter(pa.compute.equal(rows["scenario_id"], rows["scenario_id"][0]))
    sizes = []
    for part in (one.slice(0, 0), one):
        buffer = pa.BufferOutputStream()
        pq.write_table(
            part,
            buffer,
            compression="zstd",
            compression_level=3,
            use_dictionary=dictionary_columns(part.schema),  # as the stage writes it
        )
        sizes.append(buffer.getvalue().size)
    return (sizes[1] - sizes[0]) / one.num_rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--shards", type=int, default=4)
    parser.add_argument("--per-shard", type=int, default=25)
    args = parser.parse_args()
    (sample,) = TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord")
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        files = write_shards(root / "in", sample.data, args.shards, args.per_shard)
        total = args.shards * args.per_shard

        start = time.perf_counter()
        decoded = sum(1 for f in files for r in read_scenarios(f) if r.scenario is not None)
        decode_rate = decoded / (time.perf_counter() - start)

        rows: list[tuple[str, int, float, float]] = []
        rows.append(("windows stage, one core", *_run(root / "in", root / "w1")))
        rows.append(("full prep, one core", *_run(root / "in", root / "f1", FULL_PREP)))
        full = root / "f2"
        pool = ("executor=process", "executor.workers=2")
        rows.append(("full prep, 2 workers", *_run(root / "in", full, FULL_PREP, *pool)))

        windows = rows[-1][1]
        sizes = {
            "windows Parquet (zstd)": _bytes(full / "windows", "*.parquet") / windows,
            "maps Parquet (zstd)": _bytes(full / "maps", "*.parquet") / windows,
            "windows + maps Parquet, one scenario alone": sum(
                _single_scenario_parquet_bytes(full, t) for t in ("windows", "maps")
            ),
            "cache (.npy, memory-mappable)": _bytes(full / "cache", "*.npy") / windows,
            "cache arrays as one .npz per window": _npz_bytes_per_window(full),
        }

    per_scenario = rows[0][1] / total
    print(f"{total} scenarios of the real sample in {args.shards} shards; one run")
    print(f"{'read + decode, one core':46s} {decode_rate * per_scenario:8.1f} windows/s")
    for name, count, seconds, cpu in rows:
        rate = count / seconds
        # On one core the CPU time is steadier than the wall on a shared machine; a pool's
        # work happens in its workers, so its parent's CPU time says nothing.
        per_cpu = "" if "workers" in name else f"; {count / cpu:.1f} per CPU second"
        print(
            f"{name:46s} {rate:8.1f} windows/s "
            f"({100 * rate / (decode_rate * per_scenario):3.0f} % of read + decode{per_cpu})"
        )
    for name, size in sizes.items():
        print(f"bytes per window, {name:46s} {size:10.0f}")


if __name__ == "__main__":
    main()
