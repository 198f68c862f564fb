"""``prediction=world``: the world's own rollouts under every proposal, through the pipeline.

The truth it is checked against was not computed by it: the features the world's AV drew
from at each decision (``av_decisions.parquet``), computed inside the simulator from its own
observation of the traffic, against the planner's features of the prepared cache window.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from hydra import compose, initialize_config_dir

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.planning.predictors import LoggedFuturePredictor, WorldRolloutPredictor
from cpbp.planning.run import decision_rows
from cpbp.planning.scored import score_windows
from womd_tools.cli.main import main
from womd_tools.errors import InputError
from womd_tools.synth.config import WorldConfig

CONF = Path(__file__).resolve().parents[4] / "conf"


@pytest.fixture(scope="module")
def every_rollout(tmp_path_factory) -> Path:
    """A prepared world of 4 scenarios (straight, merge) storing every proposal's rollout."""
    root = tmp_path_factory.mktemp("every_rollout")
    world = root / "world"
    args = ["num_scenarios=4", "duration_s=20", "seed=4", "layouts=[straight,merge]"]
    args += ["counterfactuals=29", "progress=false"]
    assert main(["synth", f"out={world}", *args]) == 0
    stages = "+stages=[windows,maps,cache]"
    assert main(["stage=windows", stages, f"input={world}", f"out={root}", "progress=false"]) == 0
    return root


def _planning_report(root: Path, out: Path, rankers: str, predictions: str, windows: int) -> str:
    from cpbp.evaluation.planning import planning_report

    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose(
            "evaluate",
            overrides=[
                "report=planning", f"data.root={root}", "data.prepare=null", f"out={out}",
                f"report.max_windows={windows}", "report.pictures=0",
                f"report.rankers={rankers}", f"report.predictions={predictions}",
            ],
        )  # fmt: skip
    return planning_report(cfg).read_text()


def _scored(root: Path, split_name: str, predictor):
    split = CacheSplit(cache_dir(root), split_name)
    rows = decision_rows(split, root / "world" / "av_decisions.parquet", eligible_only=False)
    return split, rows, score_windows(split, rows, predictor)


def test_the_world_row_ranks_as_the_worlds_av_did(every_rollout):
    weights = WorldConfig().weight_vector
    world = WorldRolloutPredictor(
        every_rollout / "world" / "counterfactuals.parquet", every_rollout
    )
    decisions = pq.read_table(every_rollout / "world" / "av_decisions.parquet").to_pylist()
    drawn_from = {(d["scenario_id"], d["step"]): d for d in decisions}
    agree, compared = 0, 0
    for split_name in ("train", "test"):
        split, rows, scored = _scored(every_rollout, split_name, world)
        keys = split.store.keys()
        for i, row in enumerate(rows.tolist()):
            sid, index = keys[row]
            truth = drawn_from[(sid, split.layout.current_step(index))]
            offered = np.asarray(truth["valid"])  # the world's AV's proposals
            own = np.where(offered, np.array(truth["features"]) @ weights, np.inf)
            ours = np.where(offered & scored.valid[i], scored.features[i] @ weights, np.inf)
            compared += 1
            agree += set(np.argsort(own)[:3]) == set(np.argsort(ours)[:3])
    assert compared >= 10
    assert agree / compared >= 0.8, f"{agree} of {compared} windows rank the same top three"


def test_under_the_chosen_proposal_the_world_row_is_the_oracle(every_rollout):
    """Against the chosen proposal's rollout both rows see the same futures (the logged ones
    are that rollout), so the label's features agree; elsewhere the world row differs."""
    world = WorldRolloutPredictor(
        every_rollout / "world" / "counterfactuals.parquet", every_rollout
    )
    _, _, ours = _scored(every_rollout, "train", world)
    _, _, logged = _scored(every_rollout, "train", LoggedFuturePredictor())
    rows = np.arange(len(ours.label))
    interaction = slice(4, 7)  # headway, lateral distance, safety: the predictions' part
    same = np.isclose(
        ours.features[rows, ours.label, interaction],
        logged.features[rows, logged.label, interaction],
        atol=0.05,
    ).all(axis=-1)
    assert same.mean() >= 0.8
    assert not np.allclose(ours.features, logged.features)


def test_a_world_with_few_rollouts_is_refused_and_left_out_of_the_report(synth_cache, tmp_path):
    world = WorldRolloutPredictor(synth_cache / "world" / "counterfactuals.parquet", synth_cache)
    with pytest.raises(InputError, match="counterfactuals=29"):
        _scored(synth_cache, "train", world)

    report = _planning_report(synth_cache, tmp_path, "[manual]", "[oracle,world]", 4)
    assert "| oracle | manual |" in report
    assert "| world |" not in report


def test_the_planning_report_gives_the_world_row_and_the_headroom(every_rollout, tmp_path):
    report = _planning_report(
        every_rollout, tmp_path, "[planted,manual]", "[ctrv,oracle,world]", 20
    )
    assert "| world | planted |" in report
    assert "| world | manual |" in report
    assert "Reaction headroom" in report
    assert "| planted | " in report.split("Reaction headroom", 1)[1]
