"""Scaling benchmark: the full prep on one worker and on a process pool, side by side.

Run on demand::

    .venv/bin/python bench/scaling.py [--shards 8] [--per-shard 20] [--workers 1 2]
        [--rounds 2] [--code DIR]

``--shards`` shards of ``--per-shard`` copies of the real sample record (distinct scenario
ids). Each row is a fresh process running the full prep (windows + maps + cache) with
``executor=sequential`` (1 worker) or ``executor=process`` (N workers), reporting its wall
time and CPU time (its own and its workers'); rows alternate over ``--rounds`` and the best
wall time of each counts. The start-up row is a fresh process timing a pool of N spawned
workers that import the stage modules (``womd_tools.jobs.shard``) and run one trivial
task each: what a job pays before its first shard.

``--code DIR`` measures another checkout (e.g. a ``git worktree`` of an older commit) with
this environment's packages.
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
_FULL = ["+stages=[windows,maps,cache]"]
_JOB = """
import json, resource, sys, time
from womd_tools.jobs.compose import compose
from womd_tools.jobs.runner import run_job
start = time.perf_counter()
summaries = run_job(compose(sys.argv[1:]))
wall = time.perf_counter() - start
usage = [resource.getrusage(who) for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)]
cpu = sum(u.ru_utime + u.ru_stime for u in usage)
print(json.dumps({"wall_s": wall, "cpu_s": cpu, "windows": summaries[0].windows}))
"""
_START_UP = """
import json, sys, time
from womd_tools.jobs.executors import Executor
from womd_tools.jobs.shard import shard_key
workers = int(sys.argv[1])
start = time.perf_counter()
names = [f"{i}.tfrecord" for i in range(workers)]
list(Executor(kind="process", workers=workers).run(shard_key, names))
print(json.dumps({"wall_s": time.perf_counter() - start}))
"""


def _start(code: Path, script: str, args: list[str], cwd: Path) -> subprocess.Popen[str]:
    # ``python -c`` puts the working folder first on the path: run it elsewhere, so that
    # ``code`` (first on PYTHONPATH) is the project measured.
    path = f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"
    return subprocess.Popen(
        [sys.executable, "-c", script, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ) | {"PYTHONPATH": path},
        cwd=cwd,
    )


def _result(process: subprocess.Popen[str]) -> dict[str, float]:
    stdout, stderr = process.communicate()
    if process.returncode != 0:
        raise SystemExit(stderr[-3000:])
    measured: dict[str, float] = json.loads(stdout.strip().splitlines()[-1])
    return measured


def _child(code: Path, script: str, args: list[str], cwd: Path) -> dict[str, float]:
    return _result(_start(code, script, args, cwd))


def _independent(code: Path, inputs: list[Path], root: Path, n: int) -> dict[str, float]:
    """The machine's ceiling for ``n`` workers: ``n`` separate sequential jobs at once, each
    on its share of the shards, with nothing shared (no pool, no stage barrier)."""
    running = []
    for k in range(n):
        folder = root / f"share{n}-{k}"
        folder.mkdir(exist_ok=True)
        for path in inputs[k::n]:
            (folder / path.name).unlink(missing_ok=True)
            (folder / path.name).symlink_to(path)
        out = root / f"independent{n}-{k}"
        args = [f"input={folder}", f"out={out}", "progress=false", "force=true", *_FULL]
        running.append(_start(code, _JOB, [*args, "executor=sequential"], root))
    results = [_result(p) for p in running]
    return {
        "wall_s": max(r["wall_s"] for r in results),
        "cpu_s": sum(r["cpu_s"] for r in results),
        "windows": sum(r["windows"] for r in results),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shards", type=int, default=8)
    parser.add_argument("--per-shard", type=int, default=20)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--code", type=checkout, default=REPO)
    args = parser.parse_args()
    record = next(iter(TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord"))).data
    best: dict[int, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        inputs = write_shards(root / "in", record, args.shards, args.per_shard)
        ceiling: dict[int, dict[str, float]] = {}
        for round_ in range(args.rounds):
            for n in args.workers:
                pool = [] if n == 1 else ["executor=process", f"executor.workers={n}"]
                out = root / f"out{n}-{round_}"
                job = [f"input={root / 'in'}", f"out={out}", "progress=false", *_FULL, *pool]
                got = _child(args.code, _JOB, job, root)
                if n not in best or got["wall_s"] < best[n]["wall_s"]:
                    best[n] = got
                if n > 1:
                    apart = _independent(args.code, inputs, root, n)
                    if n not in ceiling or apart["wall_s"] < ceiling[n]["wall_s"]:
                        ceiling[n] = apart
        start_up = {n: _child(args.code, _START_UP, [str(n)], root) for n in args.workers if n > 1}
    base = best[args.workers[0]]["wall_s"]
    shape = f"{args.shards} shards x {args.per_shard} scenarios"
    print(f"code: {args.code}; {shape}, best of {args.rounds}")
    print("| workers | windows | wall s | windows/s | speed-up | CPU s |")
    print("|---:|---:|---:|---:|---:|---:|")
    rows = [(str(n), got) for n, got in best.items()]
    rows += [(f"{n} separate sequential jobs at once (ceiling)", got) for n, got in ceiling.items()]
    for label, got in rows:
        print(
            f"| {label} | {int(got['windows'])} | {got['wall_s']:.2f} | "
            f"{got['windows'] / got['wall_s']:.1f} | {base / got['wall_s']:.2f}x | "
            f"{got['cpu_s']:.2f} |"
        )
    for n, got in start_up.items():
        print(f"pool of {n} workers ready (spawn + imports + one task each): {got['wall_s']:.2f} s")


if __name__ == "__main__":
    main()
