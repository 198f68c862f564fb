"""A synthetic world's windows sit on its decision grid: the prep job's windows.stride and
windows.num_agents must equal the world's safety_check_s and observation.num_agents, checked
where the world is made, where it is prepared and where its cache is read."""

from __future__ import annotations

import json
import shutil

import pytest

from womd_tools.cache.store import Layout, cache_dir
from womd_tools.cli.main import main
from womd_tools.errors import ConfigError
from womd_tools.jobs.prepare import prepare


@pytest.mark.parametrize("setting", ["windows.stride=5", "windows.num_agents=8"])
def test_preparing_a_world_off_its_grid_is_refused_in_one_line(
    synth_cache, tmp_path, capsys, setting
):
    out = tmp_path / "out"
    args = [f"input={synth_cache / 'world'}", f"out={out}", "progress=false", setting]
    assert main(["stage=windows", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "safety_check_s=1 (10 steps) and observation.num_agents=10" in err[0]
    assert not out.exists()


def test_a_job_refuses_before_it_makes_its_world(tmp_path, monkeypatch):
    world, jobs = tmp_path / "world", tmp_path / "jobs"
    jobs.mkdir()
    job = {
        "synth": [f"out={world}", "num_scenarios=1", "duration_s=9.1", "safety_check_s=2.0"],
        "stages": ["windows"],
        "overrides": [f"input={world}", f"out={tmp_path / 'prep'}"],
    }
    (jobs / "odd.yaml").write_text(json.dumps(job))
    monkeypatch.setenv("WOMD_JOBS_DIR", str(jobs))
    with pytest.raises(ConfigError, match=r"safety_check_s=2 \(20 steps\).* stride=10"):
        prepare(["job=odd", "progress=false"])
    assert not world.exists()


def test_a_cache_refuses_counterfactuals_of_a_world_off_its_grid(synth_cache, tmp_path):
    layout = Layout.read(cache_dir(synth_cache))
    layout.check_world(synth_cache / "world")  # its own world agrees
    other = tmp_path / "world"
    other.mkdir()
    world = json.loads((synth_cache / "world" / "world.json").read_text())
    world["settings"]["world"]["observation"]["num_agents"] = 6
    (other / "world.json").write_text(json.dumps(world))
    with pytest.raises(ConfigError, match=r"observation\.num_agents=6; they must agree"):
        layout.check_world(other)
    shutil.rmtree(other)
    layout.check_world(other)  # no world.json: not a world, nothing to check
