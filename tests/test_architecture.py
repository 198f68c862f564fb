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
        "data": 0,
        "models": 1,
        "planning": 2,
        "training": 3,
        "tasks": 4,  # train.py's programs
        "evaluation": 4,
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
JOB_USERS = ("tasks.py", "cli.py", "evaluation/", "planning/closed_loop.py")
WORLD_USERS = ("evaluation/", "planning/closed_loop.py", "planning/recovery.py")


def test_cpbp_core_uses_neither_the_prep_engine_nor_the_world():
    root = Path(__file__).resolve().parents[1] / "cpbp"
    found = []
    for path in sorted(root.rglob("*.py")):
        where = path.relative_to(root).as_posix()
        for name in _imports(path):
            if name.startswith("womd_tools.jobs") and not where.startswith(JOB_USERS):
                found.append(f"cpbp/{where} imports {name}")
            if name.startswith("womd_tools.synth") and not where.startswith(WORLD_USERS):
                found.append(f"cpbp/{where} imports {name}")
    assert not found, "\n".join(found)


def test_the_job_settings_are_the_engines_leaf():
    """The settings module imports (anywhere, lazily too) no other module of the engine but
    its executors: no stage, manifest or runner (the registry reads the settings, not the
    reverse), so no circle runs through it."""
    path = Path(womd_tools.__file__).parent / "jobs" / "config.py"
    engine = {n for n in _imports(path) if n.startswith("womd_tools.jobs")}
    assert engine == {"womd_tools.jobs.executors"}
