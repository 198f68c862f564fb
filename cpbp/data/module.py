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


class CounterfactualBatches(Dataset[dict[str, torch.Tensor]]):
    """Training samples from a synthetic world's counterfactual rollouts: a window with a
    stored plan the AV did not take as ``plan_target`` and the other agents' futures under
    that plan as ``agent_future`` (positions; the loss reads nothing else). ``cf`` rows are
    rows of ``split``."""

    def __init__(self, split: CacheSplit, cf: Counterfactuals) -> None:
        self.split, self.cf = split, cf
        taken = cf.chosen | ~cf.plan_valid
        self.window, self.plan = np.nonzero(~taken)

    def __len__(self) -> int:
        return len(self.window)

    def share(self, rank: int, world: int) -> None:
        keep = _share(np.arange(len(self.window)), rank, world)
        self.window, self.plan = self.window[keep], self.plan[keep]

    def __getitem__(self, positions: list[int]) -> dict[str, torch.Tensor]:
        w, k = self.window[positions], self.plan[positions]
        batch = self.split.batch(self.cf.rows[w])
        batch["plan_target"] = torch.from_numpy(self.cf.plan[w, k])
        future = batch["agent_future"].clone()
        future[:, 1:, :, :2] = torch.from_numpy(self.cf.future[w, k, 1:])
        batch["agent_future"] = future
        valid = batch["agent_future_valid"].clone()
        valid[:, 1:] = torch.from_numpy(self.cf.future_valid[w, k, 1:])
        batch["agent_future_valid"] = valid
        return batch


class MixedBatches(Dataset[dict[str, torch.Tensor]]):
    """The logged windows followed by counterfactual samples, fetched together."""

    def __init__(self, logged: WindowBatches, extra: CounterfactualBatches) -> None:
        self.logged, self.extra = logged, extra

    def __len__(self) -> int:
        return len(self.logged) + len(self.extra)

    def share(self, rank: int, world: int) -> None:
        self.logged.share(rank, world)
        self.extra.share(rank, world)

    def __getitem__(self, positions: list[int]) -> dict[str, torch.Tensor]:
        at = np.asarray(positions, dtype=np.int64)
        n = len(self.logged)
        parts = [
            data[list(rows)]
            for data, rows in ((self.logged, at[at < n]), (self.extra, at[at >= n] - n))
            if len(rows)
        ]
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
    ) -> None:
        """``counterfactuals``: a synthetic world's ``counterfactuals.parquet`` whose
        samples of the training windows join the training set (``data.counterfactual_training``)."""
        super().__init__()
        self.root, self.config_hash = root, config_hash
        self.batch_size, self.num_workers = batch_size, num_workers
        self.val_fraction, self.seed = val_fraction, seed
        self.counterfactuals = counterfactuals

    def setup(self, stage: str | None = None) -> None:
        folder = cache_dir(Path(self.root), self.config_hash)
        train = CacheSplit(folder, "train")
        self.layout = train.layout
        train_rows, val_rows = scenario_split(train, self.val_fraction, self.seed)
        self.train_set: WindowBatches | MixedBatches = WindowBatches(train, train_rows)
        self.val_set = WindowBatches(train, val_rows)
        if self.counterfactuals is not None:
            cf = load(Path(self.counterfactuals), Path(self.root), train.store).among(train_rows)
            self.train_set = MixedBatches(self.train_set, CounterfactualBatches(train, cf))
        test = CacheSplit(folder, "test")
        self.test_set = WindowBatches(test, np.arange(len(test)))
        rank, world = self._rank_and_world()
        if world > 1:
            for data in (self.train_set, self.val_set, self.test_set):
                data.share(rank, world)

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
