"""The users' manual: the site builds strictly (a broken link, a missing page or anchor
fails), the README reaches every guide, and every command the guides mark runnable still
parses its settings, as its program would, without running it."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.docs.commands import commands, parse

ROOT = Path(__file__).resolve().parents[2]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
COMMANDS = [c for page in PAGES for c in commands(page, ROOT)]


def test_the_site_builds_strictly(tmp_path):
    mkdocs = shutil.which("mkdocs", path=str(Path(sys.executable).parent))
    assert mkdocs, "mkdocs is not installed (the docs extra: pip install -e '.[docs]')"
    result = subprocess.run(
        [mkdocs, "build", "--strict", "--quiet", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env=os.environ | {"NO_MKDOCS_2_WARNING": "1"},
        timeout=240,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert (tmp_path / "site" / "reference" / "womd_tools" / "index.html").is_file()


def test_the_readme_fits_on_a_page_and_reaches_every_guide():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 250
    linked = {m.split("#")[0] for m in re.findall(r"\]\(docs/([^)]+)\)", readme)}
    for target in linked:
        assert (ROOT / "docs" / target).is_file(), f"README links to a missing docs/{target}"
    guides = {
        str(p.relative_to(ROOT / "docs"))
        for folder in ("data", "research")
        for p in (ROOT / "docs" / folder).glob("*.md")
    } | {"analyst.md", "getting-started.md"}
    assert guides - linked == set(), "guide pages the README does not link to"


def test_the_guides_mark_their_commands():
    programs = {c.program for c in COMMANDS}
    assert programs == {"womd-prep", "train.py", "evaluate.py", "study.py"}
    assert len(COMMANDS) >= 40


@pytest.mark.parametrize("command", COMMANDS, ids=str)
def test_a_runnable_command_parses_its_settings(command):
    parse(command.program, command.args)
