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
        "io": 1,
        "scenario": 2,
        "behaviour": 2,
        "windows": 3,
        "synth": 3,
        "maps": 4,
        "tables": 5,
        "cache": 5,
        "render": 6,
        "jobs": 7,
        "explore": 7,  # pages of prepared outputs: reads the manifest's committed files
        "cli": 8,
    },
    "cpbp": {"data": 0, "models": 1, "planning": 2, "training": 3, "evaluation": 4},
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
