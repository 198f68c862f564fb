"""A Lightning DataModule over the tensor cache.

Batches are gathered whole: the sampler hands the dataset a list of indices and
:meth:`CacheSplit.batch` fetches them with one fancy index per shard, so there is no Python
loop per sample and no collate step. Validation holds the windows of a deterministic share
of the ``train`` split's *scenarios* (by a seeded permutation): windows of one scenario
overlap by up to 6 s, so a window-level share would validate on scenes the network trained
on. The test split is the cache's ``test`` (the prep job splits by scenario too). Under a
distributed strategy each rank takes every ``world_size``-th window of each split (the
trainer runs with ``use_distributed_sampler=false``).
"""

from __future__ import annotations

from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, RandomSampler, SequentialSampler

from cpbp.data.cache import CacheSplit, cache_dir
from cpbp.data.counterfactual import Counterfactuals, load
from womd_tools.errors import ConfigError


def _share(indices: np.ndarray, rank: int, world: int) -> np.ndarray:
    """Rank ``rank``'s windows: every ``world``-th, the remainder dropped so that all ranks
    run the same number of batches (an uneven count would hang the gradient all-reduce)."""
    even = len(indices) - len(indices) % world
    share: np.ndarray = indices[:even][rank::world]
    return share


def scenario_split(split: CacheSplit, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``split`` in (1 - ``fraction``, ``fraction``) of its scenarios (at least one
    held out), drawn by a seeded permutation of the sorted scenario ids: no scenario is on
    both sides."""
    windows = split.store.keys()  # (scenario_id, window_index) per row
    scenario = np.array([sid for sid, _ in windows])
    names, of_row = np.unique(scenario, return_inverse=True)
    order = np.random.default_rng(seed).permutation(len(names))
    held_out = np.zeros(len(names), bool)
    # At least one scenario when asked for any and there are two to share.
    count = max(round(len(names) * fraction), int(fraction > 0 and len(names) > 1))
    held_out[order[:count]] = True
    rows = np.arange(len(scenario))
    return rows[~held_out[of_row]], rows[held_out[of_row]]


class WindowBatches(Dataset[dict[str, torch.Tensor]]):
    """Indexed by a list of positions into ``indices``; returns the stacked windows."""

    def __init__(self, split: CacheSplit, indices: np.ndarray) -> None:
        self.split, self.indices = split, indices

    def __len__(self) -> int:
        return len(self.indices)

    def share(self, rank: int, world: int) -> None:
        self.indices = _share(self.indices, rank, world)

    def __getitem__(self, positions: list[int]) -> dict[str, torch.Tensor]:
        return self.split.batch(self.indices[np.asarray(positions, dtype=np.int64)])


class PairedCounterfactualBatches(Dataset[dict[str, torch.Tensor]]):
    """Training pairs from a synthetic world's counterfactual rollouts: one decision window
    under two of its stored plans, each with the other agents' futures under it.

    A sample is ``(window, plan a)``, paired with the next stored plan of the window in a
    ring, so every stored plan (the chosen one included) appears twice per epoch. A batch of
    n samples holds 2n rows: the n windows under plan a, then the same windows under their
    partner plans b; ``pair_partner`` ``(2n,)`` gives each row's partner row and
    ``agent_interacting`` ``(2n, S)`` the agents whose stored futures differ across the
    window's plans (:meth:`Counterfactuals.interacting`), what the paired-difference loss
    weighs. Logged data shows each scene under one plan only; these pairs show the same
    scene under two, so the only thing that can tell their futures apart is the plan."""

    def __init__(self, split: CacheSplit, cf: Counterfactuals) -> None:
        self.split, self.cf = split, cf
        self.interacting = cf.interacting()
        self.window, self.plan = np.nonzero(cf.plan_valid)
        count = cf.plan_valid.sum(axis=1)
        # Stored plans are packed first (plan_valid is a prefix), so the ring is (k+1) % n.
        self.partner = (self.plan + 1) % np.maximum(count[self.window], 1)
        single = count[self.window] < 2
        self.window, self.plan, self.partner = (
            a[~single] for a in (self.window, self.plan, self.partner)
        )

    def __len__(self) -> int:
        return len(self.window)

    def share(self, rank: int, world: int) -> None:
        keep = _share(np.arange(len(self.window)), rank, world)
        self.window, self.plan, self.partner = (
            a[keep] for a in (self.window, self.plan, self.partner)
        )

    def __getitem__(self, positions: list[int]) -> dict[str, torch.Tensor]:
        at = np.asarray(positions, dtype=np.int64)
        w = np.concatenate([self.window[at], self.window[at]])
        k = np.concatenate([self.plan[at], self.partner[at]])
        batch = self.split.batch(self.cf.rows[w])
        batch["plan_target"] = torch.from_numpy(self.cf.plan[w, k])
        future = batch["agent_future"].clone()
        future[:, 1:, :, :2] = torch.from_numpy(self.cf.future[w, k, 1:])
        batch["agent_future"] = future
        valid = batch["agent_future_valid"].clone()
        valid[:, 1:] = torch.from_numpy(self.cf.future_valid[w, k, 1:])
        batch["agent_future_valid"] = valid
        n = len(at)
        batch["pair_partner"] = torch.from_numpy(np.concatenate([np.arange(n) + n, np.arange(n)]))
        batch["agent_interacting"] = torch.from_numpy(self.interacting[w])
        return batch


def unpaired(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """``batch`` with the pair keys of rows that have no partner (logged windows)."""
    rows, slots = batch["agent_valid"].shape
    return batch | {
        "pair_partner": torch.full((rows,), -1, dtype=torch.int64),
        "agent_interacting": torch.zeros(rows, slots, dtype=torch.bool),
    }


class MixedBatches(Dataset[dict[str, torch.Tensor]]):
    """The logged windows followed by counterfactual pairs, fetched together (each pair
    position is two rows)."""

    def __init__(self, logged: WindowBatches, pairs: PairedCounterfactualBatches) -> None:
        self.logged, self.pairs = logged, pairs

    def __len__(self) -> int:
        return len(self.logged) + len(self.pairs)

    def share(self, rank: int, world: int) -> None:
        self.logged.share(rank, world)
        self.pairs.share(rank, world)

    def __getitem__(self, positions: list[int]) -> dict[str, torch.Tensor]:
        at = np.asarray(positions, dtype=np.int64)
        n = len(self.logged)
        parts = []
        if (at < n).any():
            parts.append(unpaired(self.logged[list(at[at < n])]))
        if (at >= n).any():
            paired = self.pairs[list(at[at >= n] - n)]
            offset = len(parts[0]["pair_partner"]) if parts else 0
            paired["pair_partner"] = paired["pair_partner"] + offset
            parts.append(paired)
        return {name: torch.cat([p[name] for p in parts]) for name in parts[0]}


class CacheDataModule(L.LightningDataModule):
    def __init__(
        self,
        root: str,
        config_hash: str | None = None,
        batch_size: int = 32,
        num_workers: int = 0,
        val_fraction: float = 0.1,
        seed: int = 0,
        counterfactuals: str | None = None,
        counterfactual_training: bool = False,
    ) -> None:
        """``counterfactuals``: a synthetic world's ``counterfactuals.parquet``; its
        validation windows are :attr:`val_counterfactuals` (what the reactivity monitor
        scores), and with ``counterfactual_training`` its pairs of the training windows join
        the training set (``data.counterfactual_training``)."""
        super().__init__()
        self.root, self.config_hash = root, config_hash
        self.batch_size, self.num_workers = batch_size, num_workers
        self.val_fraction, self.seed = val_fraction, seed
        self.counterfactuals = counterfactuals
        self.counterfactual_training = counterfactual_training
        self.val_counterfactuals: Counterfactuals | None = None
        if counterfactual_training and counterfactuals is None:
            raise ConfigError(
                "data.counterfactual_training=true needs data.counterfactuals (a synthetic "
                "world's counterfactuals.parquet)"
            )

    def setup(self, stage: str | None = None) -> None:
        folder = cache_dir(Path(self.root), self.config_hash)
        train = CacheSplit(folder, "train")
        self.layout = train.layout
        train_rows, val_rows = scenario_split(train, self.val_fraction, self.seed)
        self.train_set: WindowBatches | MixedBatches = WindowBatches(train, train_rows)
        self.val_set = WindowBatches(train, val_rows)
        # Without counterfactual training a missing file only leaves the reactivity monitor
        # without followers to measure (a prep output whose world lies elsewhere).
        wanted = self.counterfactuals is not None and (
            self.counterfactual_training or Path(self.counterfactuals).is_file()
        )
        cf = load(Path(str(self.counterfactuals)), Path(self.root), train.store) if wanted else None
        if cf is not None and self.counterfactual_training:
            pairs = PairedCounterfactualBatches(train, cf.among(train_rows))
            self.train_set = MixedBatches(self.train_set, pairs)
        test = CacheSplit(folder, "test")
        self.test_set = WindowBatches(test, np.arange(len(test)))
        rank, world = self._rank_and_world()
        if world > 1:
            for data in (self.train_set, self.val_set, self.test_set):
                data.share(rank, world)
        if cf is not None:  # positions in this rank's validation windows
            self.val_counterfactuals = cf.restricted_to(self.val_set.indices)

    def _rank_and_world(self) -> tuple[int, int]:
        trainer = getattr(self, "trainer", None)
        if trainer is None:
            return 0, 1
        return int(trainer.global_rank), int(trainer.world_size)

    def _loader(
        self, data: WindowBatches | MixedBatches, shuffle: bool
    ) -> DataLoader[dict[str, torch.Tensor]]:
        generator = torch.Generator().manual_seed(self.seed)
        base = (
            RandomSampler(range(len(data)), generator=generator)
            if shuffle
            else (SequentialSampler(range(len(data))))
        )
        return DataLoader(
            data,
            batch_size=None,
            sampler=BatchSampler(base, self.batch_size, drop_last=False),
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader[dict[str, torch.Tensor]]:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader[dict[str, torch.Tensor]]:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader[dict[str, torch.Tensor]]:
        return self._loader(self.test_set, shuffle=False)
