"""One window contract (conf/windows/): a synthetic world is made for the windows it will be
cut into, so a job makes its world for its own windows and nothing is left to reconcile;
where a world was made before (prepared later, or read by a cache), one check refuses other
windows in one line naming what differs."""

from __future__ import annotations

import json
import shutil

import pytest
from hydra import compose as compose_train
from hydra import initialize_config_dir

from cpbp.planning.pipeline import proposals
from cpbp.training.run import build
from womd_tools.cache.store import Layout, cache_dir
from womd_tools.cli.main import main
from womd_tools.configs import conf_dir
from womd_tools.errors import ConfigError
from womd_tools.jobs.prepare import prepare
from womd_tools.jobs.synth_job import compose_synth
from womd_tools.synth.files import WORLD_FILE, window_contract


@pytest.mark.parametrize(
    ("setting", "named"),
    [
        ("windows.stride=5", "windows.stride=10, these windows have windows.stride=5"),
        ("windows.num_agents=8", "windows.num_agents=10, these windows have windows.num_agents=8"),
        ("windows.max_distance_m=60", "windows.max_distance_m=100, these windows have"),
        ("windows.history_steps=11", "windows.history_steps=20, these windows have"),
    ],
)
def test_preparing_a_world_with_other_windows_is_refused_in_one_line(
    synth_cache, tmp_path, capsys, setting, named
):
    out = tmp_path / "out"
    args = [f"input={synth_cache / 'world'}", f"out={out}", "progress=false", setting]
    assert main(["stage=windows", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert named in err[0]
    assert not out.exists()


def test_a_world_is_made_for_its_windows_and_reads_them_back():
    made = compose_synth(
        ["out=unused", "windows.stride=5", "windows.history_steps=11", "windows.num_agents=6"]
    )
    world = made.world
    assert (world.safety_check_s, world.first_decision_step) == (0.5, 10)
    assert (world.observation.num_agents, world.proposals.num_steps) == (6, 50)
    recorded = json.loads(json.dumps(made.description()))["world"]
    assert window_contract(recorded) == {
        "history_steps": 11,
        "future_steps": 50,
        "stride": 5,
        "num_agents": 6,
        "max_distance_m": 100.0,
    }


@pytest.mark.parametrize(
    ("override", "follows"),
    [
        ("safety_check_s=2.0", "windows.stride"),
        ("first_decision_step=9", "windows.history_steps"),
        ("+observation.num_agents=6", "windows.num_agents"),
        ("+proposals.horizon_s=3", "windows.future_steps"),
    ],
)
def test_what_the_windows_decide_is_not_a_world_setting(override, follows):
    with pytest.raises(ConfigError, match=f"follows {follows}"):
        compose_synth(["out=unused", override])


def test_a_job_makes_its_world_for_its_own_windows_and_the_network_follows(tmp_path, monkeypatch):
    jobs, prep = tmp_path / "jobs", tmp_path / "prep"
    world = prep / "world"  # where the data group looks for its counterfactuals
    jobs.mkdir()
    windows = ["windows.stride=5", "windows.future_steps=30", "maps.routes.max_routes=3"]
    one_split = ["split.fractions.train=1.0", "split.fractions.test=0.0"]
    job = {
        "synth": [f"out={world}", "num_scenarios=1", "duration_s=9.1", "replan_s=3.0"],
        "stages": ["windows", "maps", "cache"],
        "overrides": [f"input={world}", f"out={prep}", *windows, *one_split],
    }
    (jobs / "odd.yaml").write_text(json.dumps(job))
    monkeypatch.setenv("WOMD_JOBS_DIR", str(jobs))
    settings, summaries = prepare(["job=odd", "progress=false"])
    recorded = json.loads((world / WORLD_FILE).read_text())["settings"]["world"]
    assert window_contract(recorded)["stride"] == settings.windows.stride == 5
    assert window_contract(recorded)["future_steps"] == 30
    assert summaries[0].windows > 0
    # The network and the planner's proposals take their shape from the cache made.
    with initialize_config_dir(str(conf_dir()), version_base="1.3"):
        cfg = compose_train(
            "train",
            overrides=[f"data.root={prep}", "data.prepare=null", "model.dim=16", "model.ff=32"],
        )
    _, module, data = build(cfg, tmp_path / "run")
    shape = module.net.cfg
    assert (shape.future_steps, shape.max_routes) == (30, 3)
    data.setup("fit")
    batch = next(iter(data.train_dataloader()))
    assert proposals(batch).xy.shape[2] == 30
    job["synth"] = [*job["synth"], "windows.stride=10"]  # the world's windows are the job's
    (jobs / "odd.yaml").write_text(json.dumps(job))
    with pytest.raises(ConfigError, match="made for the job's windows"):
        prepare(["job=odd", "progress=false"])


def test_a_cache_refuses_counterfactuals_of_a_world_made_for_other_windows(synth_cache, tmp_path):
    layout = Layout.read(cache_dir(synth_cache))
    layout.check_world(synth_cache / "world")  # its own world agrees
    other = tmp_path / "world"
    other.mkdir()
    world = json.loads((synth_cache / "world" / WORLD_FILE).read_text())
    world["settings"]["world"]["observation"]["num_agents"] = 6
    (other / WORLD_FILE).write_text(json.dumps(world))
    with pytest.raises(ConfigError, match=r"made for windows\.num_agents=6, these windows have"):
        layout.check_world(other)
    shutil.rmtree(other)
    layout.check_world(other)  # no world.json: not a world, nothing to check
