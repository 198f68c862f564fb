"""Layout rules that keep the data flow one-way."""

from __future__ import annotations

import ast
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import womd_tools


def test_womd_tools_imports_no_torch_or_lightning():
    modules = [m.name for m in pkgutil.walk_packages(womd_tools.__path__, "womd_tools.")]
    code = (
        "import importlib, sys\n"
        f"for name in {modules!r}: importlib.import_module(name)\n"
        "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'lightning'))\n"
        "print(','.join(bad))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == ""
    assert len(modules) > 5


# Each package may import only packages of a lower or equal rank: arrows run down the data flow.
RANKS = {
    "womd_tools": {
        "errors": 0,
        "faults": 0,
        "timing": 0,
        "geometry": 0,
        "configs": 0,
        "io": 1,
        "scenario": 2,
        "behaviour": 2,
        "windows": 3,
        "synth": 3,
        "maps": 4,
        "tables": 5,
        "cache": 5,
        "render": 6,
        "cards": 6,
        "jobs": 7,
        "explore": 7,  # pages of prepared outputs: reads the manifest's committed files
        "cli": 8,
    },
    "cpbp": {
        "parts": 0,
        "quiet": 0,
        "data": 0,
        "models": 1,
        "planning": 2,
        "training": 3,
        "tasks": 4,  # train.py's programs
        "evaluation": 4,
        "closed_loop": 4,  # drives the planner and the rankers in a world
        "cli": 5,
    },
}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


@pytest.mark.parametrize("package", sorted(RANKS))
def test_imports_run_down_the_data_flow(package):
    root = Path(__file__).resolve().parents[1] / package
    ranks = RANKS[package]
    up = []
    for path in sorted(root.rglob("*.py")):
        part = path.relative_to(root).parts[0].removesuffix(".py")
        if part not in ranks:
            continue
        for name in _imports(path):
            top, _, rest = name.partition(".")
            if package == "womd_tools" and top == "cpbp":
                up.append(f"{path}: imports {name}")
            if top != package or not rest:
                continue
            target = rest.split(".")[0]
            if target in ranks and ranks[target] > ranks[part]:
                up.append(f"{path.relative_to(root)} ({part}) imports {name}")
    assert not up, "\n".join(up)


# cpbp's core learns from caches: it never runs prep jobs nor simulates. Only these modules
# (relative to cpbp/) may use the prep engine or the synthetic world.
JOB_USERS = ("tasks.py", "cli.py", "evaluation/")
WORLD_USERS = ("evaluation/", "closed_loop/", "planning/recovery.py")
EXECUTORS = "womd_tools.jobs.executors"  # where tasks run: a leaf of the engine
# what the closed loop may use of the world: its public face, its driver seam and loop,
# and the parts of a scene it reads (never a private name)
WORLD_SEAM = (
    "womd_tools.synth.world",
    "womd_tools.synth.config",
    "womd_tools.synth.driver",
    "womd_tools.synth.loop",
    "womd_tools.synth.planted",
    "womd_tools.synth.scene",
    "womd_tools.synth.recording",
    "womd_tools.synth.observe",
    "womd_tools.synth.pedestrians",
    "womd_tools.synth.proto",
    "womd_tools.synth.roads",
)


def test_cpbp_core_uses_neither_the_prep_engine_nor_the_world():
    root = Path(__file__).resolve().parents[1] / "cpbp"
    found = []
    for path in sorted(root.rglob("*.py")):
        where = path.relative_to(root).as_posix()
        for name in _imports(path):
            if name.startswith("womd_tools.jobs") and not where.startswith(JOB_USERS):
                if where.startswith("closed_loop/") and name == EXECUTORS:
                    continue  # the closed loop's starts run on the executors, the engine's leaf
                found.append(f"cpbp/{where} imports {name}")
            if name.startswith("womd_tools.synth") and not where.startswith(WORLD_USERS):
                found.append(f"cpbp/{where} imports {name}")
    assert not found, "\n".join(found)


def test_the_closed_loop_uses_only_the_worlds_public_seam():
    """``cpbp/closed_loop`` imports no private name of ``womd_tools.synth`` and no module
    outside its seam, and of the prep engine only its executors, where the report's starts
    run (its windows come from the shared builder)."""
    root = Path(__file__).resolve().parents[1] / "cpbp" / "closed_loop"
    found = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.ImportFrom) or not node.module:
                continue
            if node.module.startswith("womd_tools.jobs") and node.module != EXECUTORS:
                found.append(f"{path.name} imports {node.module}")
            if node.module.startswith("womd_tools.synth"):
                modules = (
                    [f"{node.module}.{a.name}" for a in node.names]
                    if node.module == "womd_tools.synth"  # from womd_tools.synth import MODULE
                    else [node.module]
                )
                found += [f"{path.name} imports {m}" for m in modules if m not in WORLD_SEAM]
                private = [a.name for a in node.names if a.name.startswith("_")]
                found += [f"{path.name} imports {node.module}.{name}" for name in private]
    assert not found, "\n".join(found)


def test_the_job_settings_are_the_engines_leaf():
    """The settings module imports (anywhere, lazily too) no other module of the engine but
    its executors and its memory estimates, which are leaves too: no stage, manifest or
    runner (the registry reads the settings, not the reverse), so no circle runs through
    it."""
    jobs = Path(womd_tools.__file__).parent / "jobs"
    engine = {n for n in _imports(jobs / "config.py") if n.startswith("womd_tools.jobs")}
    assert engine == {"womd_tools.jobs.executors", "womd_tools.jobs.memory"}
    for leaf in ("executors.py", "memory.py"):
        assert not {n for n in _imports(jobs / leaf) if n.startswith("womd_tools.jobs")}, leaf
