"""Object-store outputs: the same windows + maps job into a local folder and into a bucket of
a real S3-compatible server on the loopback address (moto, ``tests/s3.py``), side by side.

Run on demand::

    .venv/bin/python bench/object_store.py [--shards 8] [--per-shard 10] [--rounds 2]

``--shards`` shards of ``--per-shard`` copies of the real sample record. Rows alternate
(local, bucket) over ``--rounds``, each a fresh process with a fresh output; the best wall
time of each counts. Printed too: the objects a bucket job leaves (tables, manifest
entries, summary), the time of a rerun that finds every shard done (a listing and one
request per file), and the time to list a table's committed files. Moto is a Python
server, slower than a cloud store per request and faster per byte (no network), so the
ratio is this protocol's cost on this machine, not a cloud figure.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench.read import SAMPLES
from tests.s3 import new_bucket, s3_server
from tests.shards import write_shards
from womd_tools.io import TFRecordReader
from womd_tools.io.output import Output
from womd_tools.jobs.manifest import committed_files


def _job(inputs: Path, out: str) -> float:
    args = ["stage=windows", "+stages=[windows,maps]", f"input={inputs}", f"out={out}"]
    start = time.perf_counter()
    result = subprocess.run(
        [sys.executable, "-m", "womd_tools.cli.main", *args, "progress=false"],
        capture_output=True,
        text=True,
    )
    if result.returncode != 0:
        raise SystemExit(result.stderr)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shards", type=int, default=8)
    parser.add_argument("--per-shard", type=int, default=10)
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    (record,) = TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord")
    with tempfile.TemporaryDirectory() as scratch, s3_server():
        inputs = Path(scratch) / "in"
        write_shards(inputs, record.data, args.shards, args.per_shard)
        local, bucket = [], []
        for r in range(args.rounds):
            local.append(_job(inputs, str(Path(scratch) / f"local{r}")))
            out = f"{new_bucket()}/run"
            bucket.append(_job(inputs, out))
        rerun = _job(inputs, out)
        output = Output.of(out)
        start = time.perf_counter()
        files = committed_files(out, "windows")
        listing = time.perf_counter() - start
        objects = output.files("")
    records = args.shards * args.per_shard
    print(f"{args.shards} shards x {args.per_shard} records, windows + maps, best of {args.rounds}")
    print(f"local folder   {min(local):6.2f} s   ({', '.join(f'{t:.2f}' for t in local)})")
    print(f"bucket (moto)  {min(bucket):6.2f} s   ({', '.join(f'{t:.2f}' for t in bucket)})")
    print(f"bucket / local {min(bucket) / min(local):6.2f}x for {records} records")
    print(f"rerun in the bucket, every shard done: {rerun:.2f} s")
    print(f"objects in the bucket: {len(objects)}; committed windows files: {len(files)}")
    print(f"committed_files(windows): {1000 * listing:.1f} ms")


if __name__ == "__main__":
    main()
