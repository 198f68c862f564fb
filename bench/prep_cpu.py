"""The full prep's CPU time on one core, for comparing two checkouts on a noisy machine.

Run on demand::

    .venv/bin/python bench/prep_cpu.py [--input DIR] [--pairs 4] --code DIR [--code DIR ...]

Each measurement is a fresh process running the full prep (windows + maps + cache,
sequential) of ``--input`` (default: 8 shards of 25 copies of the real sample record) with
the checkout ``--code`` first on the path, reporting windows per CPU second of that
process; the checkouts alternate, ``--pairs`` times. CPU time moves less than wall time when
other work shares the machine, and alternating spreads what drift remains over both.

Then the outputs are compared: every table's content (its rows, without the file's
metadata) and every cache array's bytes must be the same for each checkout, or the run
says which differ.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import pyarrow as pa
import pyarrow.parquet as pq

from bench import checkout
from bench.read import SAMPLES
from tests.shards import write_shards
from womd_tools.io import TFRecordReader

_JOB = """
import sys, time
from womd_tools.jobs.compose import compose
from womd_tools.jobs.runner import run_job
settings = compose([f"input={sys.argv[1]}", f"out={sys.argv[2]}", "progress=false",
                    "+stages=[windows,maps,cache]", "executor=sequential"])
cpu = time.process_time()
windows = run_job(settings)[0].windows
print(windows, windows / (time.process_time() - cpu))
"""


def _windows_per_cpu_second(code: Path, inputs: Path, out: Path) -> tuple[int, float]:
    # Run outside any checkout, so that ``code`` (first on PYTHONPATH) is what is measured.
    path = f"{code}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"
    result = subprocess.run(
        [sys.executable, "-c", _JOB, str(inputs), str(out)],
        env=dict(os.environ) | {"PYTHONPATH": path},
        cwd=out.parent,
        capture_output=True,
        text=True,
        check=False,
    )
    if result.returncode != 0:
        raise SystemExit(result.stderr[-3000:])
    windows, rate = result.stdout.split()
    return int(windows), float(rate)


def output_digests(out: Path) -> dict[str, str]:
    """SHA-256 of every table's rows (the IPC bytes of its content, the file's metadata and
    encoding aside) and of every cache array file, by path under ``out``."""
    digests = {}
    for path in sorted(out.rglob("*")):
        if path.suffix == ".parquet":
            table = pq.read_table(path).replace_schema_metadata(None)
            sink = pa.BufferOutputStream()
            with pa.ipc.new_stream(sink, table.schema) as writer:
                writer.write_table(table)
            content = sink.getvalue().to_pybytes()
        elif path.suffix == ".npy":
            content = path.read_bytes()
        else:
            continue
        digests[path.relative_to(out).as_posix()] = hashlib.sha256(content).hexdigest()
    return digests


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--input", type=Path, help="TFRecords (default: the sample shards)")
    parser.add_argument("--pairs", type=int, default=4)
    parser.add_argument("--code", type=checkout, action="append", required=True)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        inputs = args.input
        if inputs is None:
            record = next(iter(TFRecordReader(SAMPLES / "motion_data_one_scenario.tfrecord")))
            write_shards(root / "in", record.data, 8, 25)
            inputs = root / "in"
        rates: dict[Path, list[float]] = {code: [] for code in args.code}
        digests: dict[Path, dict[str, str]] = {}
        for k in range(args.pairs):
            for code in args.code:
                out = root / f"out-{k}-{len(rates[code])}-{code.name}"
                windows, rate = _windows_per_cpu_second(code, inputs, out)
                rates[code].append(rate)
                digests.setdefault(code, output_digests(out))
    print(f"{inputs}: {windows} windows; windows per CPU second, {args.pairs} alternating runs")
    for code, values in rates.items():
        listed = ", ".join(f"{v:.1f}" for v in values)
        print(f"{code}: {listed} (mean {sum(values) / len(values):.1f})")
    # Runs side by side share the machine's mood: the ratio within each pair, and their median.
    first, *others = args.code
    for code in others:
        ratios = sorted(b / a for a, b in zip(rates[first], rates[code], strict=True))
        listed = ", ".join(f"{r:.2f}" for r in ratios)
        median = statistics.median(ratios)
        print(f"{code.name} / {first.name} within each pair: {listed} (median {median:.2f}x)")
    for code in others:
        a, b = digests[first], digests[code]
        differ = sorted(k for k in a.keys() | b.keys() if a.get(k) != b.get(k))
        verdict = "the same" if not differ else f"DIFFERENT in {len(differ)}: {differ[:5]}"
        print(f"outputs of {code.name} against {first.name}: {len(a)} files, {verdict}")


if __name__ == "__main__":
    main()
