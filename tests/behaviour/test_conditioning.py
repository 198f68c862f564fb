"""The paper's central claim on a trained network: a conditional CMP makes the AV's
followers brake when the plan brakes, and the non-conditional one does not.

Slow (``-m slow``): a small dense world is made and prepared, then a small CMP is trained
for a fixed number of steps (about 2 minutes on a 2-core CPU) with counterfactual pairs.
The truth it is judged against is the world's own rollouts under the held-out windows'
stored plans, which the network never saw: the test split's scenarios.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir

from cpbp.data.module import CacheDataModule
from cpbp.evaluation.prediction import split_counterfactuals
from cpbp.models.reactivity import follower_response, most_likely
from cpbp.training.run import build
from womd_tools.cli.main import main as womd_prep

pytestmark = pytest.mark.slow

CONF = Path(__file__).resolve().parents[2] / "conf"

NETWORK = ["model.dim=32", "model.heads=4", "model.ff=128", "model.lr=1e-3"]
STEPS = 240


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    root = tmp_path_factory.mktemp("interactive")
    dense = ["traffic.vehicle_spacing_m=18", "traffic.spawn_rate_per_s=0.25"]
    pool = ["executor=process", "executor.workers=2", "progress=false"]
    args = ["num_scenarios=24", "duration_s=20", "seed=3", "scenarios_per_shard=4"]
    assert womd_prep(["synth", f"out={root / 'world'}", *args, *dense, *pool]) == 0
    stages = "+stages=[windows,maps,cache]"
    prep = ["stage=windows", stages, f"input={root / 'world'}", f"out={root}", *pool]
    assert womd_prep(prep) == 0
    return root


def _response(world, fusion: str, tmp_path) -> tuple[float, float, int]:
    """Trains ``fusion`` for STEPS steps; the held-out followers' mean response to the
    fastest vs the slowest stored plan, predicted and true, and their count."""
    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"data.root={world}",
                "data.prepare=null",
                f"fusion={fusion}",
                *NETWORK,
                f"+trainer.max_steps={STEPS}",
                "trainer.max_epochs=100",
                "logger.csv=false",
                "logger.tensorboard=false",
                "model.reactivity_every_n_steps=null",
            ],
        )
    trainer, module, data = build(cfg, tmp_path)
    trainer.fit(module, datamodule=data)
    test = CacheDataModule(str(world), batch_size=32, val_fraction=0.0)
    test.setup()
    cf = split_counterfactuals(cfg.data, test, "test")
    network = module.net.eval()
    response = follower_response(
        most_likely(network), lambda rows: test.test_set[rows.tolist()], cf
    )
    predicted = float(np.mean(response.predicted_fast - response.predicted_slow))
    true = float(np.mean(response.true_fast - response.true_slow))
    return predicted, true, len(response)


def test_early_fusion_makes_the_followers_respond_to_the_plan(world, tmp_path):
    predicted, true, followers = _response(world, "early", tmp_path / "early")
    assert followers >= 10
    assert true > 3.0  # the world's followers do react
    assert predicted >= 0.3 * true, (predicted, true, followers)


def test_the_non_conditional_network_does_not(world, tmp_path):
    predicted, true, _ = _response(world, "none", tmp_path / "none")
    assert true > 3.0
    assert predicted == 0.0
