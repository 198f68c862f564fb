"""The paper's central claim on a trained network: a conditional CMP makes the AV's
followers brake when the plan brakes, and the non-conditional one does not; and the trained
network is more accurate than the physics it starts from.

Slow (``-m slow``): a small dense world is made and prepared, then a small CMP is trained
for a fixed number of steps (about 2 minutes on a 2-core CPU) with counterfactual pairs.
The truth it is judged against is the world's own rollouts under the held-out windows'
stored plans, which the network never saw: the test split's scenarios.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from cpbp.evaluation.prediction import split_counterfactuals
from cpbp.models.baselines import along_own_lane, constant_velocity
from cpbp.models.objectives import mode_errors, targets
from cpbp.models.reactivity import follower_response, most_likely
from cpbp.training.run import build
from womd_tools.cli.main import main as womd_prep

# The world and two trainings take minutes: beyond the suite's 300 s per test.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

CONF = Path(__file__).resolve().parents[2] / "conf"

NETWORK = ["model.dim=32", "model.heads=4", "model.ff=128", "model.lr=1e-3"]
STEPS = 240
TRAINED: dict[str, tuple] = {}  # fusion -> (network, data module), for the accuracy test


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
    """Trains ``fusion`` for STEPS steps; the held-out followers' (validation and test
    scenarios) mean response to the fastest vs the slowest stored plan, predicted and true,
    and their count."""
    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = compose(
            "train",
            overrides=[
                f"data.root={world}",
                "data.prepare=null",
                "data.val_fraction=0.25",
                f"fusion={fusion}",
                *NETWORK,
                f"+trainer.max_steps={STEPS}",
                "trainer.max_epochs=100",
                "logger.csv=false",
                "logger.tensorboard=false",
                "callbacks.reactivity=null",
            ],
        )
    trainer, module, data = build(cfg, tmp_path)
    trainer.fit(module, datamodule=data)
    TRAINED[fusion] = (module.net.eval(), data)
    predict = most_likely(module.net.eval())
    held_out = [
        (data.val_set, data.val_counterfactuals),
        (data.test_set, split_counterfactuals(cfg.data, data, "test")),
    ]
    gaps: dict[str, list[np.ndarray]] = {"predicted": [], "true": []}
    for source, cf in held_out:
        assert cf is not None
        response = follower_response(predict, lambda rows, s=source: s[rows.tolist()], cf)
        gaps["predicted"].append(response.predicted_fast - response.predicted_slow)
        gaps["true"].append(response.true_fast - response.true_slow)
    predicted, true = np.concatenate(gaps["predicted"]), np.concatenate(gaps["true"])
    return float(predicted.mean()), float(true.mean()), len(true)


def test_early_fusion_makes_the_followers_respond_to_the_plan(world, tmp_path):
    predicted, true, followers = _response(world, "early", tmp_path / "early")
    assert followers >= 10
    assert true > 3.0  # the world's followers do react
    assert predicted >= 0.3 * true, (predicted, true, followers)


def test_the_non_conditional_network_does_not(world, tmp_path):
    predicted, true, _ = _response(world, "none", tmp_path / "none")
    assert true > 3.0
    assert predicted == 0.0


def test_the_trained_network_beats_constant_velocity_and_its_modes_beat_its_prior(world, tmp_path):
    """On the held-out test scenarios: the most likely mode is more accurate than constant
    velocity, and every agent's best mode than the physics prior the network starts from
    (the decaying acceleration along the own lane): what its modes learned is information
    the prior does not have. The truth is the world's logged futures. An untrained network
    fails the second (its modes are its prior)."""
    if "early" not in TRAINED:
        _response(world, "early", tmp_path / "early")
    network, data = TRAINED["early"]
    cfg = network.cfg
    sums = {"network": 0.0, "best mode": 0.0, "constant velocity": 0.0, "prior": 0.0}
    count = 0
    for batch in data.test_dataloader():
        target = targets(batch)
        with torch.no_grad():
            prediction = network(batch)
        errors = mode_errors(prediction, target)  # (B, K, N, T)
        sums["network"] += float(errors[:, 0].sum())  # ranked: mode 0 the most likely
        sums["best mode"] += float(errors.sum(-1).min(1).values.sum())
        for name, guess in (
            ("constant velocity", constant_velocity(batch, cfg.future_steps, cfg.time_step_s)),
            ("prior", along_own_lane(batch, cfg.future_steps, cfg.time_step_s, 1.0, True)),
        ):
            sums[name] += float(mode_errors(guess, target).sum())
        count += int(target.valid.sum())
    ade = {name: value / count for name, value in sums.items()}
    assert count > 1000
    # After 240 steps the most likely mode is near its prior, not yet below it (measured
    # 1.11 against 1.07 m, constant velocity 1.35 m; the README's learning curve): what is
    # learned shows first in the modes (every agent's best: 0.77 m).
    assert ade["network"] < 0.9 * ade["constant velocity"], ade
    assert ade["best mode"] < 0.8 * ade["prior"], ade
