"""The tensor cache as torch tensors: a thin wrapper of ``womd_tools.cache.store``, which owns
the on-disk contract (``layout.json``, the arrays, their checks).

``torch.from_numpy`` wraps the memory-mapped arrays without a copy. Arrays keep the dtypes
the layout names (map channels are float16 on disk to halve the cache; cast on the device,
where it is free).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from womd_tools.cache import store
from womd_tools.cache.store import CacheError, Layout, cache_dir

__all__ = ["CacheError", "CacheSplit", "Layout", "cache_dir"]


class CacheSplit:
    """All windows of one split of one cache; :meth:`batch` and :meth:`window` as tensors."""

    def __init__(self, folder: Path | str, split: str) -> None:
        self.store = store.CacheSplit(folder, split)
        self.layout: Layout = self.store.layout
        self.split = split

    def __len__(self) -> int:
        return len(self.store)

    def array(self, name: str) -> np.ndarray:
        """One array of every window of the split (only that array is read)."""
        return self.store.array(name)

    def window(self, i: int) -> dict[str, torch.Tensor]:
        """Window ``i`` as tensors that share memory with the mapped files (no copy)."""
        return {name: torch.from_numpy(a) for name, a in self.store.window(i).items()}

    def batch(self, indices: np.ndarray | list[int]) -> dict[str, torch.Tensor]:
        """Windows ``indices`` stacked along a new first axis, in the order given."""
        return {name: torch.from_numpy(a) for name, a in self.store.rows(indices).items()}
