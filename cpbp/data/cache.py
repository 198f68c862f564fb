"""Reading the tensor cache that ``womd-prep stage=cache`` writes, as torch tensors.

A split is a set of shard folders (``split=<name>/<shard>/<array>.npy``). Every array is
memory-mapped copy-on-write (``mmap_mode="c"``): pages are read from disk on first touch, and
``torch.from_numpy`` wraps them without a copy. :meth:`CacheSplit.window` returns views of one
window; :meth:`CacheSplit.batch` gathers many windows with one fancy index per shard, with no
Python loop per window.

Arrays keep the dtypes the layout names (map channels are float16 on disk to halve the
cache; cast on the device, where it is free).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

LAYOUT_FILE = "layout.json"


class CacheError(ValueError):
    """A cache folder that is missing, ambiguous or does not match its layout."""


def cache_dir(out: Path | str, config_hash: str | None = None) -> Path:
    """``<out>/cache/<config_hash>``; the hash may be left out when only one cache exists."""
    root = Path(out) / "cache"
    if config_hash is not None:
        folder = root / config_hash
        if not (folder / LAYOUT_FILE).is_file():
            raise CacheError(f"{folder}: no {LAYOUT_FILE}; run womd-prep stage=cache")
        return folder
    found = sorted(p.parent for p in root.glob(f"*/{LAYOUT_FILE}"))
    if not found:
        raise CacheError(f"{root}: no cache; run womd-prep stage=cache (or a job that does)")
    if len(found) > 1:
        names = ", ".join(p.name for p in found)
        raise CacheError(f"{root} holds caches of several configs ({names}); name one")
    return found[0]


@dataclass(frozen=True)
class ArrayInfo:
    name: str
    shape: tuple[int, ...]
    dtype: str
    channels: tuple[str, ...]


def read_layout(folder: Path) -> dict[str, ArrayInfo]:
    raw = json.loads((folder / LAYOUT_FILE).read_text())
    return {
        a["name"]: ArrayInfo(a["name"], tuple(a["shape"]), a["dtype"], tuple(a["channels"]))
        for a in raw["arrays"]
    }


class CacheSplit:
    """All windows of one split of one cache, in shard-name order."""

    def __init__(self, folder: Path | str, split: str) -> None:
        self.folder = Path(folder)
        self.split = split
        self.layout = read_layout(self.folder)
        shards = sorted(p for p in (self.folder / f"split={split}").glob("*") if p.is_dir())
        self.shards: list[dict[str, np.ndarray]] = [self._open(p) for p in shards]
        self.shard_names = [p.name for p in shards]
        sizes = [len(s[next(iter(self.layout))]) for s in self.shards]
        self.offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])

    def _open(self, shard: Path) -> dict[str, np.ndarray]:
        arrays = {}
        for name, info in self.layout.items():
            path = shard / f"{name}.npy"
            if not path.is_file():
                raise CacheError(f"{path}: missing; rebuild with womd-prep stage=cache force=true")
            array = np.load(path, mmap_mode="c", allow_pickle=False)
            if array.shape[1:] != info.shape or array.dtype != np.dtype(info.dtype):
                raise CacheError(
                    f"{path}: {array.dtype}{array.shape[1:]} per window, layout says "
                    f"{info.dtype}{info.shape}"
                )
            arrays[name] = array
        return arrays

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def _locate(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if index.size and (index.min() < 0 or index.max() >= len(self)):
            raise IndexError(f"window index out of range 0..{len(self) - 1} in split {self.split}")
        shard = np.searchsorted(self.offsets, index, side="right") - 1
        return shard, index - self.offsets[shard]

    def array(self, name: str) -> np.ndarray:
        """One array of every window of the split (only that array is read)."""
        if not self.shards:
            info = self.layout[name]
            return np.zeros((0, *info.shape), info.dtype)
        return np.concatenate([shard[name] for shard in self.shards])

    def window(self, i: int) -> dict[str, torch.Tensor]:
        """Window ``i`` as tensors that share memory with the mapped files (no copy)."""
        shard, row = self._locate(np.asarray([i]))
        arrays = self.shards[int(shard[0])]
        return {name: torch.from_numpy(a[int(row[0]), ...]) for name, a in arrays.items()}

    def batch(self, indices: np.ndarray | list[int]) -> dict[str, torch.Tensor]:
        """Windows ``indices`` stacked along a new first axis, in the order given."""
        index = np.asarray(indices, dtype=np.int64)
        shard, row = self._locate(index)
        parts: dict[str, list[np.ndarray]] = {name: [] for name in self.layout}
        order = np.argsort(shard, kind="stable")
        for s in np.unique(shard).tolist():
            rows = row[shard == s]
            for name, array in self.shards[s].items():
                parts[name].append(array[rows])
        restore = np.argsort(order, kind="stable")
        return {
            name: torch.from_numpy(np.concatenate(chunks)[restore])
            if chunks
            else torch.from_numpy(np.zeros((0, *self.layout[name].shape), self.layout[name].dtype))
            for name, chunks in parts.items()
        }
