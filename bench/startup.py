"""Start-up benchmark: how long the CLI takes before and around a little work.

Run on demand::

    .venv/bin/python bench/startup.py [--repeats 5] [--code DIR]

Each row is a fresh ``womd-prep`` process (``python -m womd_tools.cli.main``, as the console
script runs it), timed from start to exit, median of ``--repeats``: ``--help``, ``inspect``
of the real sample record, and the full prep (windows + maps + cache) of that one record.
``--code DIR`` measures another checkout (e.g. a ``git worktree`` of an older commit).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from bench import checkout
from bench.read import SAMPLES

REPO = Path(__file__).resolve().parents[1]


def _seconds(code: Path, args: list[str], cwd: Path) -> float:
    # Run outside the checkout, so that ``code`` (first on PYTHONPATH) is what is measured.
    path = f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "womd_tools.cli.main", *args],
        env=dict(os.environ) | {"PYTHONPATH": path},
        cwd=cwd,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--code", type=checkout, default=REPO)
    args = parser.parse_args()
    record = SAMPLES / "motion_data_one_scenario.tfrecord"
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        rows = {
            "womd-prep --help": lambda k: ["--help"],
            "womd-prep inspect (one record)": lambda k: ["inspect", str(record)],
            "womd-prep full prep (one record)": lambda k: [
                f"input={record}",
                f"out={root / f'out{k}'}",
                "+stages=[windows,maps,cache]",
                "progress=false",
            ],
        }
        print(f"code: {args.code}; median of {args.repeats} fresh processes")
        print("| command | seconds |")
        print("|---|---:|")
        for name, command in rows.items():
            times = [_seconds(args.code, command(k), root) for k in range(args.repeats)]
            print(f"| {name} | {statistics.median(times):.2f} |")


if __name__ == "__main__":
    main()
