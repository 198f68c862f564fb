"""The memory estimates jobs refuse settings by (womd_tools/jobs/memory.py) against the peak
they bound.

Run on demand::

    .venv/bin/python bench/estimates.py [--scenarios 64] [--counterfactuals 29]

Two fresh processes, each with the sequential executor (the process is the worker), report
their peak RSS (``ru_maxrss`` of the child) beside the estimate the same settings give:

- ``womd-prep synth`` of ``--scenarios`` 20 s scenes with ``--counterfactuals`` stored
  rollouts per decision (the rows the job gathers before writing them);
- the full prep (windows + maps + cache) of that world's shards with 40 agents, 16 routes
  and a window every 5 steps (the windows, routes and row groups one worker holds).

An estimate is an upper bound when its ratio to the peak stays at or above 1.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from womd_tools.jobs.compose import compose
from womd_tools.jobs.synth_job import compose_synth, world_memory

GIB = 2**30
PREP = ["windows.num_agents=40", "maps.routes.max_routes=16", "windows.stride=5"]


# The child runs the command and prints its own peak (kilobytes on Linux).
CHILD = (
    "import resource, sys; from womd_tools.cli.main import main; status = main(sys.argv[1:]); "
    "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(status)"
)


def _peak_of(args: list[str]) -> float:
    """GiB: the peak RSS of ``womd-prep ARGS`` run to its end in a fresh process."""
    done = subprocess.run(
        [sys.executable, "-c", CHILD, *args], check=True, capture_output=True, text=True
    )
    return int(done.stdout.split()[-1]) * 1024 / GIB


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenarios", type=int, default=64)
    parser.add_argument("--counterfactuals", type=int, default=29)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        world, shards = Path(tmp) / "world", Path(tmp) / "shards"
        synth = [
            "synth",
            f"out={world}",
            f"num_scenarios={args.scenarios}",
            f"counterfactuals={args.counterfactuals}",
            "progress=false",
        ]
        estimate = world_memory(compose_synth(synth[1:])).total / GIB
        peak = _peak_of(synth)
        print(f"synth   estimate {estimate:6.2f} GiB  peak {peak:6.2f} GiB  x{estimate / peak:.2f}")
        # The shards alone: a prep job refuses windows settings a world disagrees with.
        shards.mkdir()
        for shard in world.glob("synthetic.tfrecord-*"):
            shutil.copy(shard, shards / shard.name)
        prep = ["+stages=[windows,maps,cache]", f"input={shards}", f"out={Path(tmp) / 'p'}"]
        estimate = compose([*prep, *PREP]).memory_estimate().total / GIB
        peak = _peak_of([*prep, *PREP, "progress=false"])
        print(f"prep    estimate {estimate:6.2f} GiB  peak {peak:6.2f} GiB  x{estimate / peak:.2f}")


if __name__ == "__main__":
    main()
