"""Shared fixtures. The real WOMD samples are found through one setting:

``WOMD_SAMPLES_DIR`` (default ``../shared/womd_samples`` beside the repository). Where they
are missing, tests that need them are skipped locally and fail under CI (``CI`` set).
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SAMPLES_DIR = Path(os.environ.get("WOMD_SAMPLES_DIR", REPO.parent / "shared" / "womd_samples"))
SCENARIO_FILE = "motion_data_one_scenario.tfrecord"
EXAMPLE_FILE = "motion_data_one_example.tfrecord"


def _sample(name: str) -> Path:
    path = SAMPLES_DIR / name
    if not path.is_file():
        message = f"real WOMD sample {path} is missing; set WOMD_SAMPLES_DIR"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def scenario_path() -> Path:
    return _sample(SCENARIO_FILE)


@pytest.fixture(scope="session")
def example_path() -> Path:
    return _sample(EXAMPLE_FILE)


@pytest.fixture(scope="session")
def scenario_bytes(scenario_path: Path) -> bytes:
    from womd_tools.io import TFRecordReader

    (record,) = TFRecordReader(scenario_path)
    return record.data


@pytest.fixture(scope="session")
def synth_cache(tmp_path_factory) -> Path:
    """A prepared synthetic world (2 scenarios of 20 s: 26 windows) with its tensor cache."""
    from womd_tools.cli.main import main

    root = tmp_path_factory.mktemp("synth_cache")
    world = root / "world"
    args = ["num_scenarios=3", "duration_s=20", "seed=11", "scenarios_per_shard=3"]
    assert main(["synth", f"out={world}", *args, "progress=false"]) == 0
    stages = "+stages=[windows,maps,cache]"
    assert main(["stage=windows", stages, f"input={world}", f"out={root}", "progress=false"]) == 0
    return root


@pytest.fixture(scope="session")
def synth_world_scenarios(synth_cache: Path) -> list:
    """The decoded scenarios of ``synth_cache``'s world (one per layout it cycles through)."""
    from womd_tools.io.fs import list_tfrecords
    from womd_tools.scenario.reader import read_scenarios

    return [
        record.scenario
        for path in list_tfrecords(str(synth_cache / "world"))
        for record in read_scenarios(path)
    ]


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    """One line at the end when tests were skipped for want of the real samples: how many,
    and the setting that points to them (expected in a clone not beside ``../shared``)."""
    skipped = terminalreporter.stats.get("skipped", [])
    missing = sum("real WOMD sample" in str(getattr(r, "longrepr", "")) for r in skipped)
    if missing:
        terminalreporter.write_line(
            f"{missing} tests skipped: the real WOMD samples are not in {SAMPLES_DIR}; "
            "set WOMD_SAMPLES_DIR to the folder holding them (README: Development)"
        )
