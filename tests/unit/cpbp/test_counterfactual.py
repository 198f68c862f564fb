"""Counterfactual ground truth joined to the cache: the chosen plan's rollout is the logged
future, the other plans differ, and training pairs carry them."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from cpbp.data import counterfactual
from cpbp.data.cache import CacheSplit as TorchSplit
from cpbp.data.module import CacheDataModule, PairedCounterfactualBatches
from cpbp.models.cmp import Prediction
from cpbp.models.objectives import paired_difference, shared_best_mode, targets
from cpbp.models.reactivity import follower_response, plan_effect
from womd_tools.cache.store import CacheSplit, cache_dir


def _load(synth_cache, split: str):
    store = CacheSplit(cache_dir(synth_cache), split)
    cf = counterfactual.load(synth_cache / "world" / "counterfactuals.parquet", synth_cache, store)
    return store, cf


def test_the_chosen_plan_rolls_out_to_the_logged_future(synth_cache):
    store, cf = _load(synth_cache, "train")
    assert len(cf) >= 3
    assert cf.chosen[:, 0].all()
    assert cf.plan_valid.sum(1).min() >= 2
    rows = store.rows(cf.rows)
    # The AV's logged first second is its chosen plan's (the next safety check may redraw).
    plan_error = np.linalg.norm(cf.plan[:, 0, :10, :2] - rows["plan_target"][:, :10, :2], axis=-1)
    assert plan_error.max() < 0.05
    # The other agents' logged futures are their rollouts under the chosen plan.
    both = cf.future_valid[:, 0, 1:, :10] & rows["agent_future_valid"][:, 1:, :10]
    assert both.sum() > 100
    error = np.linalg.norm(cf.future[:, 0, 1:, :10] - rows["agent_future"][:, 1:, :10, :2], axis=-1)
    assert np.percentile(error[both], 99) < 0.05
    # Under a plan with another final speed, the AV's plan differs, and some agents' futures.
    speed = cf.plan[:, :, -1, 3]
    differs = np.abs(speed[:, 1:] - speed[:, :1]) > 2.0
    assert differs.any()
    assert cf.interacting().any()


def test_pairs_show_one_window_under_two_of_its_plans(synth_cache):
    store, cf = _load(synth_cache, "train")
    pairs = PairedCounterfactualBatches(TorchSplit(cache_dir(synth_cache), "train"), cf)
    assert len(pairs) == int(cf.plan_valid.sum())  # every stored plan leads one pair
    batch = pairs[[0, 1, 2]]
    partner = batch["pair_partner"].numpy()
    np.testing.assert_array_equal(partner, [3, 4, 5, 0, 1, 2])
    w = np.concatenate([pairs.window[[0, 1, 2]]] * 2)
    k = np.concatenate([pairs.plan[[0, 1, 2]], pairs.partner[[0, 1, 2]]])
    assert (k[:3] != k[3:]).all()
    torch.testing.assert_close(batch["plan_target"], torch.from_numpy(cf.plan[w, k]))
    torch.testing.assert_close(
        batch["agent_future"][:, 1:, :, :2], torch.from_numpy(cf.future[w, k, 1:])
    )
    assert torch.equal(
        batch["agent_future_valid"][:, 1:], torch.from_numpy(cf.future_valid[w, k, 1:])
    )
    assert torch.equal(batch["agent_interacting"], torch.from_numpy(cf.interacting()[w]))
    # Both rows of a pair are the window's own history: only the plan tells them apart.
    torch.testing.assert_close(
        batch["agent_history"], torch.from_numpy(store.rows(cf.rows[w])["agent_history"])
    )
    data = CacheDataModule(str(synth_cache), batch_size=4)
    data.setup()
    mixed = CacheDataModule(
        str(synth_cache),
        batch_size=4,
        counterfactuals=str(synth_cache / "world" / "counterfactuals.parquet"),
        counterfactual_training=True,
    )
    mixed.setup()
    assert len(mixed.train_set) > len(data.train_set)
    assert mixed.val_counterfactuals is not None
    # A batch of logged windows and pairs: logged rows have no partner, pairs point at
    # each other across the concatenation.
    n = len(mixed.train_set.logged)
    both = mixed.train_set[[0, 1, n, n + 1]]
    partner = both["pair_partner"].numpy()
    np.testing.assert_array_equal(partner, [-1, -1, 4, 5, 2, 3])
    assert not both["agent_interacting"][:2].any()


def test_the_paired_difference_is_zero_only_when_the_plan_effect_is_right(synth_cache):
    _, cf = _load(synth_cache, "train")
    pairs = PairedCounterfactualBatches(TorchSplit(cache_dir(synth_cache), "train"), cf)
    batch = pairs[list(range(len(pairs)))]
    target = targets(batch)
    interacting = batch["agent_interacting"][:, 1:]
    assert interacting.any()

    def predicting(displacement):
        mean = displacement[:, None].expand(-1, 3, -1, -1, -1)
        return Prediction(mean, torch.ones_like(mean), torch.zeros(len(mean), 3))

    partner = batch["pair_partner"]
    k = torch.zeros_like(partner)

    def term(displacement, partner=partner):
        return paired_difference(predicting(displacement), target, partner, interacting, k)

    assert float(term(target.displacement)) == 0.0
    # The truth plus anything plan-blind (the same in both rows of a pair) is as good.
    offset = target.displacement + torch.randn(1, *target.displacement.shape[1:])
    assert float(term(offset)) < 1e-9
    # Ignoring the plan (each pair predicted alike) is not.
    blind = target.displacement.clone()
    half = len(blind) // 2
    blind[half:] = blind[:half]
    assert float(term(blind)) > 1e-3
    assert term(blind, torch.full_like(partner, -1)) is None


def test_the_rows_of_a_pair_share_the_mode_best_for_both():
    # Row 0 alone prefers mode 0, row 1 mode 1; together mode 2 is best. Row 2 is unpaired.
    per_mode = torch.tensor([[1.0, 5.0, 2.0], [5.0, 1.0, 2.0], [3.0, 0.5, 1.0]])
    errors = per_mode[:, :, None, None]  # (B, K, N=1, T=1)
    partner = torch.tensor([1, 0, -1])
    assert shared_best_mode(errors, partner).tolist() == [2, 2, 1]
    assert shared_best_mode(errors, None).tolist() == [0, 1, 1]


def test_follower_response_measures_what_a_predictor_does_with_the_plan(synth_cache):
    """The metric itself: predictions that are the world's own rollouts respond exactly as
    the world does; predictions that ignore the plan do not respond at all."""
    store, cf = _load(synth_cache, "train")

    def windows(rows):
        return {k: torch.from_numpy(v) for k, v in store.rows(rows).items()}

    stored = {
        cf.plan[w, k].tobytes(): (w, k) for w, k in zip(*np.nonzero(cf.plan_valid), strict=True)
    }

    def rollouts(batch, plans):
        """The stored future under the very plan asked for, as a displacement."""
        current = batch["agent_history"][:, 1:, -1, None, :2].numpy()
        found = [stored[plan.tobytes()] for plan in plans]
        return np.stack([cf.future[w, k, 1:] for w, k in found]) - current

    def constant(batch, plans):
        return np.zeros((*batch["agent_history"].shape[:2], plans.shape[1], 2))[:, 1:]

    exact = follower_response(rollouts, windows, cf)
    assert len(exact) > 0
    np.testing.assert_allclose(exact.predicted_fast, exact.true_fast, atol=1e-4)
    np.testing.assert_allclose(exact.predicted_slow, exact.true_slow, atol=1e-4)
    assert (exact.true_fast - exact.true_slow).mean() > 1.0  # followers do react
    blind = follower_response(constant, windows, cf)
    np.testing.assert_array_equal(blind.predicted_fast, blind.predicted_slow)
    # Every interacting agent's end-point change: the world's rollouts track it with slope
    # 1, a plan-blind predictor with slope 0.
    tracked = plan_effect(rollouts, windows, cf)
    assert len(tracked) > 0
    assert tracked.slope == pytest.approx(1.0, abs=1e-4)
    assert plan_effect(constant, windows, cf).slope == 0.0


def test_each_agent_may_take_its_own_best_mode():
    # Agent 0 is best in mode 0, agent 1 in mode 1; jointly mode 2 is best for both.
    per_agent = torch.tensor([[[1.0, 4.0], [4.0, 1.0], [2.0, 2.0]]])  # (B=1, K=3, N=2)
    errors = per_agent[..., None]  # (B, K, N, T=1)
    assert shared_best_mode(errors, None).tolist() == [2]
    assert shared_best_mode(errors, None, per_agent=True).tolist() == [[0, 1]]
