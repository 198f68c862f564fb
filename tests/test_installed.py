"""A non-editable install works: the wheel carries the configs, the job files and the card
template, and every program finds them inside the installed package, not in a checkout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """The wheel unpacked into a folder of its own (what pip puts in site-packages)."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"  # built from a copy: setuptools writes build/ beside the source
    source.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md", "womd_tools", "cpbp", "conf", "jobs"):
        if (ROOT / name).is_dir():
            ignore = shutil.ignore_patterns("__pycache__", "*.egg-info")
            shutil.copytree(ROOT / name, source / name, ignore=ignore)
        else:
            shutil.copy(ROOT / name, source / name)
    (source / "data_cards").mkdir()
    shutil.copy(ROOT / "data_cards" / "template.md", source / "data_cards")
    build = [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run([*build, str(source), "-w", str(tmp)], check=True, capture_output=True)
    (wheel,) = tmp.glob("*.whl")
    site = tmp / "site"
    with zipfile.ZipFile(wheel) as archive:
        archive.extractall(site)
    return site


def _run(site: Path, code: str, cwd: Path) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("WOMD_")}
    env["PYTHONPATH"] = str(site)  # ahead of the checkout's editable install
    result = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_the_wheel_finds_its_configs_inside_the_package(installed, tmp_path):
    out = _run(
        installed,
        "import womd_tools, cpbp\n"
        "from womd_tools.configs import card_template, conf_dir, jobs_dir\n"
        "print(womd_tools.__file__, cpbp.__file__)\n"
        "print(conf_dir(), jobs_dir(), card_template())\n"
        "assert (conf_dir() / 'train.yaml').is_file() and card_template().is_file()\n"
        "assert (jobs_dir() / 'synth_small.yaml').is_file()\n",
        tmp_path,
    )
    assert str(ROOT) not in out
    assert out.count(str(installed)) == 5


def test_the_programs_compose_from_the_installed_configs(installed, tmp_path):
    prep = _run(
        installed,
        "import sys\nfrom womd_tools.cli.main import main\n"
        "sys.exit(main(['job=synth_small', '--help']))\n",
        tmp_path,
    )
    assert f"from {installed / 'womd_tools' / 'conf' / 'prep.yaml'}" in prep
    assert [line.split() for line in prep.splitlines() if "card.dataset" in line] == [
        ["card.dataset", "synth_small"]
    ]
    train = _run(
        installed,
        "import sys\nsys.argv = ['cpbp-train', '--cfg', 'job', 'model=irl', 'ranker=manual']\n"
        "from cpbp.cli import train\ntrain()\n",
        tmp_path,
    )
    assert "_target_: cpbp.tasks.learn_cost" in train
    assert "_target_: cpbp.planning.rankers.ManualCost" in train
