"""Memory benchmark: peak RSS of one worker against the records in its shard.

Run on demand::

    .venv/bin/python bench/memory.py [--records 1 20 80 320] [--code DIR]

Each measurement is a fresh process running the full prep (windows + maps + cache, the
sequential executor: the process *is* the worker) on one shard of ``N`` copies of the real
sample record (distinct scenario ids), reporting its own peak RSS (``ru_maxrss``). A
per-worker bound holds when the peak stays flat as ``N`` grows.

``--code DIR`` measures another checkout of the project (e.g. a ``git worktree`` of an
older commit) with this environment's packages: its ``womd_tools`` comes first on the path.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import checkout
from bench.read import SAMPLES
from tests.shards import write_shards
from womd_tools.io import TFRecordReader

REPO = Path(__file__).resolve().parents[1]
# Runs in the measured process: the job, then its own peak RSS and window count as JSON.
_CHILD = """
import json, resource, sys
from womd_tools.jobs.compose import compose
from womd_tools.jobs.runner import run_job
summaries = run_job(compose(sys.argv[1:]))
peak_kib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"peak_mib": peak_kib / 1024, "windows": summaries[0].windows}))
"""


def measure(shard: Path, out: Path, code: Path) -> dict[str, float]:
    # ``python -c`` puts the working folder first on the path: run it in the output's
    # parent, so that ``code`` (first on PYTHONPATH) is the project measured.
    env = dict(os.environ) | {"PYTHONPATH": f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    args = [f"input={shard}", f"out={out}", "progress=false", "+stages=[windows,maps,cache]"]
    result = subprocess.run(
        [sys.executable, "-c", _CHILD, *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=out.parent,
        check=False,
    )
    if result.returncode != 0:
        raise SystemExit(result.stderr[-3000:])
    measured: dict[str, float] = json.loads(result.stdout.strip().splitlines()[-1])
    return measured


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--records", type=int, nargs="+", default=[1, 20, 80, 320])
    parser.add_argument(
        "--code", type=checkout, default=REPO, help="the checkout to measure (default: this one)"
    )
    args = parser.parse_args()
    print(f"code: {args.code}")
    record = next(iter(TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord"))).data
    print("| records per shard | windows | peak RSS (MiB) | MiB per record over 1 |")
    print("|---:|---:|---:|---:|")
    base = None
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.records:
            folder = Path(tmp) / f"in{n}"
            (shard,) = write_shards(folder, record, 1, n)
            got = measure(shard, Path(tmp) / f"out{n}", args.code)
            base = got["peak_mib"] if base is None else base
            slope = (got["peak_mib"] - base) / max(n - args.records[0], 1)
            print(f"| {n} | {int(got['windows'])} | {got['peak_mib']:.0f} | {slope:.2f} |")


if __name__ == "__main__":
    main()
