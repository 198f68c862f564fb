"""Layout rules that keep the data flow one-way."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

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
