"""Synthetic world benchmark: scenarios/s for 20 s scenarios, per layout and on two workers.

Run on demand::

    .venv/bin/python bench/synth.py [--per-layout 3] [--total 200]
    .venv/bin/python bench/synth.py --breakdown
    .venv/bin/python bench/synth.py --compare /path/to/other/checkout [--rounds 2]

In one run: the simulation alone per layout (one core), then ``womd-prep synth`` end to end
(simulation + protos + TFRecords) for ``--total`` scenarios on a process pool of two.
``--breakdown`` instead times, in one 20 s scenario per layout, the AV's rollouts of the
traffic: at decisions (all proposals at once) and at safety checks (its committed plan).
Each run first says what the compiled traffic kernels (``womd_tools/synth/kernels.py``) cost
a fresh process: a short scenario with an empty compile cache, then with the cache.
``--compare`` instead measures the CPU seconds of one 20 s scenario per layout (seed 7,
scenario *i* of layout *i*) in fresh processes of this checkout and of another (``git
worktree add DIR COMMIT``), alternately for ``--rounds`` rounds, and prints the ratios.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from womd_tools.jobs.synth_job import compose_synth, run_synth
from womd_tools.synth import scene
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate


def breakdown(cfg: WorldConfig) -> None:
    """Per layout: how many rollouts of each kind, of how many agents, and their time."""
    timed: list[tuple[bool, int, float]] = []  # (at a decision, agents, seconds)
    rollouts = scene.Scene.rollouts

    def timed_rollouts(self: scene.Scene, script: tuple, t: int) -> scene.Rollouts:
        start = time.perf_counter()
        out = rollouts(self, script, t)
        timed.append((script[0].shape[0] > 1, len(out.agents), time.perf_counter() - start))
        return out

    scene.Scene.rollouts = timed_rollouts  # type: ignore[method-assign]
    print(
        "| layout | scenario s | decision rollouts | agents | ms each | safety rollouts | ms each |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|")
    for i, layout in enumerate(LAYOUTS):
        timed.clear()
        start = time.perf_counter()
        simulate(i, "bench", layout, 7, cfg)
        total = time.perf_counter() - start
        decisions = [(a, s) for d, a, s in timed if d]
        checks = [s for d, _, s in timed if not d]
        agents = sum(a for a, _ in decisions) / max(len(decisions), 1)
        per_decision = 1000 * sum(s for _, s in decisions) / max(len(decisions), 1)
        per_check = 1000 * sum(checks) / max(len(checks), 1)
        print(
            f"| {layout} | {total:.2f} | {len(decisions)} | {agents:.1f} | {per_decision:.1f} | "
            f"{len(checks)} | {per_check:.1f} |"
        )
    scene.Scene.rollouts = rollouts  # type: ignore[method-assign]


_FIRST_USE = (
    "import time; t = time.perf_counter()\n"
    "from womd_tools.synth.world import WorldConfig, simulate\n"
    "simulate(0, 'first', 'merge', 1, WorldConfig(duration_s=3.0))\n"
    "print(time.perf_counter() - t)\n"
)


def first_use() -> None:
    """Seconds for a fresh process to import the world and simulate a 3 s scenario, with an
    empty compile cache (the kernels compile) and then with the cache it left."""
    with tempfile.TemporaryDirectory() as cache:
        env = os.environ | {"NUMBA_CACHE_DIR": cache}
        root = str(Path(__file__).resolve().parents[1])
        env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
        run = [sys.executable, "-c", _FIRST_USE]
        cold, warm = (
            float(subprocess.run(run, env=env, capture_output=True, text=True, check=True).stdout)
            for _ in range(2)
        )
    print(f"first use in a fresh process: {cold:.1f} s compiling the kernels, {warm:.1f} s cached")


_PER_LAYOUT = (
    "import json, time\n"
    "from womd_tools.synth.roads import LAYOUTS\n"
    "from womd_tools.synth.world import WorldConfig, simulate\n"
    "simulate(0, 'warm', 'merge', 1, WorldConfig(duration_s=3.0))  # imports, compiled code\n"
    "out = {}\n"
    "for i, layout in enumerate(LAYOUTS):\n"
    "    start = time.process_time()\n"
    "    simulate(i, 'bench', layout, 7, WorldConfig(duration_s=20.0))\n"
    "    out[layout] = time.process_time() - start\n"
    "print(json.dumps(out))\n"
)


def compare(other: Path, rounds: int) -> None:
    """CPU seconds per 20 s scenario and layout, here and in ``other``, alternately."""
    here = Path(__file__).resolve().parents[1]
    times: dict[Path, list[dict[str, float]]] = {other: [], here: []}
    for _ in range(rounds):
        for tree in times:
            env = os.environ | {"PYTHONPATH": str(tree)}
            run = [sys.executable, "-c", _PER_LAYOUT]
            done = subprocess.run(
                run, env=env, cwd=tree, capture_output=True, text=True, check=True
            )
            times[tree].append(json.loads(done.stdout.splitlines()[-1]))
    print(f"CPU s per 20 s scenario, {rounds} rounds alternating; before: {other}")
    print("| layout | before | after | ratio |")
    print("|---|---:|---:|---:|")
    mean = dict.fromkeys(times, 0.0)
    for layout in LAYOUTS:
        cells = []
        for tree in times:
            runs = [t[layout] for t in times[tree]]
            mean[tree] += sum(runs) / len(runs) / len(LAYOUTS)
            cells.append(", ".join(f"{t:.2f}" for t in runs))
        ratio = sum(t[layout] for t in times[other]) / sum(t[layout] for t in times[here])
        print(f"| {layout} | {cells[0]} | {cells[1]} | {ratio:.2f}x |")
    print(f"| mean | {mean[other]:.2f} | {mean[here]:.2f} | {mean[other] / mean[here]:.2f}x |")
    print(f"scenarios of 20 s per CPU second, after: {1 / mean[here]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--per-layout", type=int, default=3)
    parser.add_argument("--total", type=int, default=200)
    parser.add_argument("--breakdown", action="store_true")
    parser.add_argument("--compare", type=Path, help="another checkout to measure against")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    if args.compare:
        compare(args.compare.resolve(), args.rounds)
        return
    cfg = WorldConfig(duration_s=20.0)
    first_use()
    if args.breakdown:
        breakdown(cfg)
        return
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
