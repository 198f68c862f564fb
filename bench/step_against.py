"""The world's step here against the step of another checkout, one step at a time: the old
code's world records the inputs and outputs of a share of its steps (the real world's and
every rollout's), and this checkout's compiled step runs each from the same input. It
prints how many discrete fields (route, activity) differ and the largest difference of
each float field. Written for issue 27's compiled step against the numpy step before it::

    git worktree add /tmp/numpy-step 136dbf7
    .venv/bin/python bench/step_against.py /tmp/numpy-step

The other checkout must step through ``Scene.advance(state, walking, t, scripted,
agents)`` (the numpy step, before world format 5).
"""

from __future__ import annotations

import argparse
import os
import pickle
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_RECORD = """
import pickle, sys
import numpy as np
from womd_tools.synth import scene as scene_mod
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate

def fields(x):
    return tuple(getattr(x, f).copy() for f in x.__dataclass_fields__)

records, advance, current = [], scene_mod.Scene.advance, {}
def recorded(self, state, walking, t, scripted, agents=None):
    out = advance(self, state, walking, t, scripted, agents)
    if np.random.default_rng(len(records) + t).random() < 0.3:  # a share of every kind
        records.append(dict(scene=current["scene"], t=t, state=fields(state),
            walking=fields(walking), script=tuple(np.array(p) for p in scripted),
            agents=None if agents is None else agents.copy(), moved=fields(out[0]),
            walked=fields(out[1])))
    return out
scene_mod.Scene.advance = recorded
for i, layout in enumerate(LAYOUTS):
    current["scene"] = (i, layout)
    simulate(i, "step", layout, 7, WorldConfig(duration_s=9.0))
pickle.dump(records, open(sys.argv[1], "wb"))
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("other", type=Path, help="a checkout with the numpy step")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from womd_tools.synth.pedestrians import WalkerState
    from womd_tools.synth.scene import Scene
    from womd_tools.synth.traffic import State
    from womd_tools.synth.world import WorldConfig

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "steps.pkl"
        env = os.environ | {"PYTHONPATH": str(args.other.resolve())}
        subprocess.run(
            [sys.executable, "-c", _RECORD, str(path)], env=env, cwd=args.other, check=True
        )
        records = pickle.loads(path.read_bytes())
    cfg, scenes = WorldConfig(duration_s=9.0), {}
    discrete, worst = 0, dict[str, float]()
    for r in records:
        index, layout = r["scene"]
        if r["scene"] not in scenes:  # the scene as drawn; its later draws do not matter here
            scenes[r["scene"]] = Scene(np.random.default_rng([7, index]), layout, cfg)
        m = r["state"][0].shape[0]
        script = tuple(np.asarray(p, float).reshape(m, 1) for p in r["script"])
        state, walking, _ = scenes[r["scene"]].run(
            State(*r["state"]), WalkerState(*r["walking"]), r["t"], script, r["agents"]
        )
        names, before = State._fields + WalkerState._fields, (*r["moved"], *r["walked"])
        for name, new, old in zip(names, (*state, *walking), before, strict=True):
            if new.dtype.kind in "bi":
                discrete += int((new != old).sum())
                continue
            finite = np.isfinite(old)
            discrete += int((np.isfinite(new) != finite).sum())
            gap = np.abs(new[finite] - old[finite]).max(initial=0.0)
            worst[name] = max(worst.get(name, 0.0), float(gap))
    kinds = sorted({r["state"][0].shape[0] for r in records})
    print(f"{len(records)} steps compared (batches of {kinds} worlds)")
    print(f"discrete fields that differ: {discrete}")
    print("largest float difference: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


if __name__ == "__main__":
    main()
