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
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

_RECORD = """
import sys
import numpy as np
from womd_tools.synth import scene as scene_mod
from womd_tools.synth.roads import LAYOUTS
from womd_tools.synth.world import WorldConfig, simulate

arrays, advance, current = {}, scene_mod.Scene.advance, {"kept": 0}

def keep(prefix, parts):
    for i, part in enumerate(parts):
        arrays[f"{prefix}{i}"] = np.array(part)

def fields(x):
    return [getattr(x, f) for f in x.__dataclass_fields__]

def recorded(self, state, walking, t, scripted, agents=None):
    out = advance(self, state, walking, t, scripted, agents)
    n = current["kept"]
    if np.random.default_rng(n + t).random() < 0.3:  # a share of every kind of step
        current["kept"] += 1
        keep(f"{n}/scene", [current["index"], t, -1 if agents is None else 0])
        keep(f"{n}/agents", [agents if agents is not None else []])
        keep(f"{n}/state", fields(state))
        keep(f"{n}/walking", fields(walking))
        keep(f"{n}/script", scripted)
        keep(f"{n}/moved", fields(out[0]))
        keep(f"{n}/walked", fields(out[1]))
    return out

scene_mod.Scene.advance = recorded
for i, layout in enumerate(LAYOUTS):
    current["index"] = i
    simulate(i, "step", layout, 7, WorldConfig(duration_s=9.0))
np.savez(sys.argv[1], **arrays)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("other", type=Path, help="a checkout with the numpy step")
    args = parser.parse_args()
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from womd_tools.synth.roads import LAYOUTS
    from womd_tools.synth.scene import Scene
    from womd_tools.synth.state import State, WalkerState
    from womd_tools.synth.world import WorldConfig

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "steps.npz"
        env = os.environ | {"PYTHONPATH": str(args.other.resolve())}
        subprocess.run(
            [sys.executable, "-c", _RECORD, str(path)], env=env, cwd=args.other, check=True
        )
        with np.load(path, allow_pickle=False) as saved:
            arrays = {key: saved[key] for key in saved.files}

    def parts(n: int, name: str, count: int) -> list[np.ndarray]:
        return [arrays[f"{n}/{name}{i}"] for i in range(count)]

    cfg, scenes = WorldConfig(duration_s=9.0), {}
    discrete, worst = 0, dict[str, float]()
    records = sorted({int(key.split("/")[0]) for key in arrays})
    batches = set()
    for n in records:
        index, t, subset = (int(x) for x in parts(n, "scene", 3))
        if index not in scenes:  # the scene as drawn; its later draws do not matter here
            scenes[index] = Scene(np.random.default_rng([7, index]), LAYOUTS[index], cfg)
        state = State(*parts(n, "state", len(State._fields)))
        m = state.s.shape[0]
        batches.add(m)
        script = tuple(p.astype(float).reshape(m, 1) for p in parts(n, "script", 4))
        agents = None if subset < 0 else arrays[f"{n}/agents0"]
        walking = WalkerState(*parts(n, "walking", len(WalkerState._fields)))
        new_state, new_walking, _ = scenes[index].run(state, walking, t, script, agents)
        before = (
            *parts(n, "moved", len(State._fields)),
            *parts(n, "walked", len(WalkerState._fields)),
        )
        names = State._fields + WalkerState._fields
        for name, new, old in zip(names, (*new_state, *new_walking), before, strict=True):
            if new.dtype.kind in "bi":
                discrete += int((new != old).sum())
                continue
            finite = np.isfinite(old)
            discrete += int((np.isfinite(new) != finite).sum())
            gap = np.abs(new[finite] - old[finite]).max(initial=0.0)
            worst[name] = max(worst.get(name, 0.0), float(gap))
    print(f"{len(records)} steps compared (batches of {sorted(batches)} worlds)")
    print(f"discrete fields that differ: {discrete}")
    print("largest float difference: " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items()))


if __name__ == "__main__":
    main()
