"""The CMP network, its training module and the train.py configs."""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.data.module import CacheDataModule
from cpbp.models.cmp import CMP, CMPConfig, Prediction
from cpbp.models.objectives import loss, training_targets, window_metrics
from cpbp.tasks import train_network
from cpbp.training.cmp_module import CMPModule
from cpbp.training.run import build

CONF = Path(__file__).resolve().parents[4] / "conf"
TINY = {"dim": 32, "heads": 4, "ff": 64, "dropout": 0.0}
FUSIONS = sorted(p.stem for p in (CONF / "fusion").glob("*.yaml"))


@pytest.fixture(scope="module")
def split(synth_cache):
    return CacheSplit(cache_dir(synth_cache), "train")


@pytest.fixture(scope="module")
def batch(split):
    return split.batch(np.arange(min(8, len(split))))


@pytest.mark.parametrize("map_tokens", ["points", "pooled"])
@pytest.mark.parametrize("fusion", FUSIONS)
def test_output_shapes_for_every_fusion(batch, fusion, map_tokens):
    net = CMP(CMPConfig(**TINY, fusion=fusion, map_tokens=map_tokens))
    out = net(batch)
    b = batch["agent_history"].shape[0]
    assert out.mean.shape == (b, 3, 10, 50, 2)
    assert out.scale.shape == (b, 3, 10, 50, 2)
    assert out.logits.shape == (b, 3)
    assert torch.isfinite(out.mean).all()
    assert (out.scale > 0).all()


def test_a_tiny_model_overfits_one_batch(split):
    batch = split.batch(np.arange(4))
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion="early"))
    optimizer = torch.optim.Adam(net.parameters(), lr=1e-2)
    target = training_targets(net.cfg, batch)

    def fitted() -> tuple[float, float]:
        with torch.no_grad():
            total = float(loss(net(batch, ranked=False), target, displacement_weight=1.0)[0])
            ade = window_metrics(net(batch), target)["marginal_min_ade"].nanmean()
        return total, float(ade)

    start_loss, start_ade = fitted()
    for _ in range(250):
        total, _ = loss(net(batch, ranked=False), target, displacement_weight=1.0)
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
    end_loss, end_ade = fitted()
    assert end_loss < 0.1 * start_loss
    # Training starts from the physics prior (decaying acceleration along the own lane,
    # about 0.25 m here) and must fit far below it: every agent's best mode.
    assert end_ade < 0.5 * start_ade, (start_ade, end_ade)


def _slower(plan: torch.Tensor) -> torch.Tensor:
    other = plan.clone()
    other[..., 0] = other[..., 0] * 0.2  # the AV slows down: its plan covers a fifth
    other[..., 3] = other[..., 3] * 0.2
    return other


@pytest.mark.parametrize("plan_frame", ["agent", "av"])
@pytest.mark.parametrize("fusion", FUSIONS)
def test_a_fresh_network_is_the_non_conditional_one(batch, fusion, plan_frame):
    """The reaction head's output layer starts at zero: whatever the plan, a fresh network
    predicts what its plan-blind path does."""
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion=fusion, plan_frame=plan_frame)).eval()
    plan = batch["plan_target"]
    with torch.no_grad():
        a, b = net(batch, plan), net(batch, _slower(plan))
    torch.testing.assert_close(a.mean, b.mean)
    torch.testing.assert_close(a.logits, b.logits)


@pytest.mark.parametrize(
    ("fusion", "sensitive"), [("early", True), ("late", True), ("none", False)]
)
def test_the_plan_is_learned_in_only_with_fusion(split, fusion, sensitive):
    """A few steps on windows whose targets depend on the plan (shifted by what the plan
    covers) make a fused network's prediction move with the plan; ``none`` cannot."""
    batch = split.batch(np.arange(4))
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion=fusion))
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)
    plans = [batch["plan_target"], _slower(batch["plan_target"])]
    for _ in range(15):
        for plan in plans:
            shifted = dict(batch)
            future = batch["agent_future"].clone()
            future[..., :2] += plan[:, None, :, :2] * 0.3  # the agents follow the plan
            shifted["agent_future"] = future
            total, _ = loss(net(shifted, plan), training_targets(net.cfg, shifted))
            optimizer.zero_grad()
            total.backward()
            optimizer.step()
    net.eval()
    with torch.no_grad():
        gap = (net(batch, plans[0]).mean - net(batch, plans[1]).mean).abs().mean()
    assert (float(gap) > 0.05) is sensitive, float(gap)


def _assert_batched_equals_one_at_a_time(net: CMP, split) -> None:
    window = split.batch([0])
    plans = split.batch(np.arange(6) % len(split))["plan_target"]
    batched = net.predict_plans(window, plans, batched=True)
    single = net.predict_plans(window, plans, batched=False)
    torch.testing.assert_close(batched.mean, single.mean, rtol=1e-4, atol=1e-4)
    torch.testing.assert_close(batched.logits, single.logits, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("plan_frame", ["agent", "av"])
@pytest.mark.parametrize("plan_offset", [True, False])
def test_batched_plan_inference_equals_one_plan_at_a_time_in_every_plan_path(
    split, plan_frame, plan_offset
):
    torch.manual_seed(0)
    cfg = CMPConfig(**TINY, fusion="early_late", plan_frame=plan_frame, plan_offset=plan_offset)
    net = CMP(cfg).eval()
    if plan_offset:  # a trained reaction head: a zero one would hide a broadcasting error
        torch.nn.init.normal_(net.reaction.steps_out.weight, std=0.1)
        torch.nn.init.normal_(net.reaction.logit.weight, std=0.1)
    _assert_batched_equals_one_at_a_time(net, split)


@pytest.mark.parametrize("map_tokens", ["points", "pooled"])
def test_batched_plan_inference_equals_one_plan_at_a_time(split, map_tokens):
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion="early_late", map_tokens=map_tokens)).eval()
    _assert_batched_equals_one_at_a_time(net, split)


def test_loader_batches_without_a_python_loop_per_sample(synth_cache):
    data = CacheDataModule(str(synth_cache), batch_size=4, val_fraction=0.5)
    data.setup()
    loader = data.train_dataloader()
    first = next(iter(loader))
    assert first["agent_history"].shape[0] == 4
    assert first["routes"].dtype == torch.float16
    total = sum(b["agent_history"].shape[0] for b in loader)
    assert total == len(data.train_set)
    assert len(data.train_set) + len(data.val_set) == len(
        CacheSplit(cache_dir(synth_cache), "train")
    )
    # Validation holds whole scenarios: none of its windows' scenes is trained on.
    keys = data.train_set.split.store.keys()
    scenes = [{keys[i][0] for i in part.indices} for part in (data.train_set, data.val_set)]
    assert scenes[0]
    assert scenes[1]
    assert not scenes[0] & scenes[1]


def _config(synth_cache, *overrides):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(
            "train",
            overrides=[
                f"data.root={synth_cache}",
                "data.prepare=null",
                "logger.tensorboard=false",
                *overrides,
            ],
        )


@pytest.mark.parametrize("experiment", ["smoke", "paper"])
def test_every_experiment_config_runs_fast_dev_run(synth_cache, tmp_path, experiment):
    cfg = _config(synth_cache, f"experiment={experiment}", "debug=fast_dev_run")
    metrics = train_network(cfg, tmp_path)
    assert "train/loss" in metrics


def test_seeded_runs_repeat_and_checkpoints_round_trip(synth_cache, tmp_path):
    cfg = _config(synth_cache, "experiment=smoke", "fusion=early")
    first = train_network(cfg, tmp_path / "a")
    second = train_network(cfg, tmp_path / "b")
    assert first["val/min_ade"] == second["val/min_ade"]
    assert first["train/loss"] == second["train/loss"]
    last = tmp_path / "a" / "checkpoints" / "last.ckpt"
    restored = CMPModule.load_from_checkpoint(last, weights_only=True).eval()
    trainer, module, data = build(cfg, tmp_path / "c")
    data.setup()
    window = next(iter(data.val_dataloader()))
    state = torch.load(last, weights_only=True)["state_dict"]
    module.load_state_dict(state)
    module.eval()
    with torch.no_grad():
        torch.testing.assert_close(restored(window).mean, module(window).mean)
    assert isinstance(trainer, L.Trainer)


def test_last_ckpt_is_the_last_state_and_resumes_there(synth_cache, tmp_path):
    """Two epochs where the second does not improve (learning rate 0: the same validation
    score twice): ``best.ckpt`` stays at epoch 0, ``last.ckpt`` is step 2x, and resuming
    from it continues there."""
    worse = ["experiment=smoke", "trainer.max_epochs=2", "model.lr=0", "data.batch_size=4"]
    train_network(_config(synth_cache, *worse), tmp_path / "a")
    folder = tmp_path / "a" / "checkpoints"
    assert sorted(p.name for p in folder.iterdir()) == ["best.ckpt", "last.ckpt"]
    last = torch.load(folder / "last.ckpt", weights_only=True)
    best = torch.load(folder / "best.ckpt", weights_only=True)
    steps_per_epoch = 3  # experiment=smoke: limit_train_batches=3
    assert (last["epoch"], last["global_step"]) == (1, 2 * steps_per_epoch)
    assert best["global_step"] == steps_per_epoch  # the second epoch did not improve
    resumed = _config(
        synth_cache, worse[0], worse[3], f"ckpt_path={folder / 'last.ckpt'}", "trainer.max_epochs=3"
    )
    with pytest.warns(UserWarning, match="exists and is not empty"):
        train_network(resumed, tmp_path / "a")
    again = torch.load(folder / "last.ckpt", weights_only=True)
    assert (again["epoch"], again["global_step"]) == (2, 3 * steps_per_epoch)


@pytest.mark.parametrize("fusion", ["none", "early"])
def test_reactivity_is_logged_while_training_and_reported_last(
    synth_cache, tmp_path, capsys, fusion
):
    cfg = _config(
        synth_cache,
        "experiment=smoke",
        f"fusion={fusion}",
        "data.counterfactual_training=true",
        "callbacks.reactivity.every_n_steps=2",
    )
    metrics = train_network(cfg, tmp_path)
    assert "train/paired" in metrics or fusion == "none"
    (log,) = tmp_path.glob("csv/version_*/metrics.csv")
    header = log.read_text().splitlines()[0].split(",")
    assert "val/plan_shuffle_gap" in header
    assert "val/follower_response_ratio" in header
    rows = [line.split(",") for line in log.read_text().splitlines()[1:]]
    gaps = [
        float(r[header.index("val/plan_shuffle_gap")])
        for r in rows
        if r[header.index("val/plan_shuffle_gap")]
    ]
    assert len(gaps) >= 2  # steps 0 and 2, and the end
    if fusion == "none":
        assert gaps == [0.0] * len(gaps)
        assert metrics["val/follower_response_m"] == 0.0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("at the end of training (validation): ADE "), last
    assert "constant velocity" in last
    assert "followers' response" in last
    assert "val/ade_most_likely" in header


def test_each_agents_modes_are_ranked_by_its_own_scores():
    """``mode_scores=agent``: joint mode j holds every agent's j-th most likely mode, and
    the joint scores are the agents' mean probabilities by rank (mode 0 the most likely)."""
    # Two agents, three modes: agent 0 prefers mode 2, agent 1 mode 0; agent 2 is padding.
    agent_logits = torch.tensor([[[0.0, 3.0, 9.0], [1.0, 2.0, 0.0], [5.0, 1.0, 0.0]]])
    agent_logits = agent_logits.transpose(1, 2)  # (B=1, K=3, N=3)
    mean = torch.arange(3.0)[None, :, None, None, None].expand(1, 3, 3, 4, 2)  # mode k at k
    raw = Prediction(mean, torch.ones_like(mean), torch.zeros(1, 3), agent_logits=agent_logits)
    ranked = raw.ranked(torch.tensor([[True, True, False]]))
    first = ranked.mean[0, :, :, 0, 0]  # (K, N): which raw mode each rank holds
    assert first[:, 0].tolist() == [2.0, 1.0, 0.0]
    assert first[:, 1].tolist() == [1.0, 0.0, 2.0]
    probability = ranked.logits.exp()[0]
    expected = (agent_logits[0, :, :2].softmax(0).sort(0, descending=True).values).mean(-1)
    torch.testing.assert_close(probability, expected)
    assert (probability[:-1] >= probability[1:]).all()


def test_a_network_ranks_its_modes_unless_asked_not_to(batch):
    torch.manual_seed(0)
    net = CMP(CMPConfig(**TINY, fusion="early")).eval()
    with torch.no_grad():
        raw, ranked = net(batch, ranked=False), net(batch)
    torch.testing.assert_close(ranked.mean, raw.ranked(batch["agent_valid"][:, 1:]).mean)
    assert (ranked.logits[:, :-1] >= ranked.logits[:, 1:]).all()
