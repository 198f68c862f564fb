"""The one owner of the tensor cache's on-disk contract: ``layout.json`` and the arrays.

``<out>/cache/<config_hash>/layout.json`` names every array's per-window shape, dtype and
channels, the time step and the history / future lengths, and the files that hold them:
``split=<name>/<shard>/<file>.npy``, one per array except the routes, which are stored
packed (``womd_tools/cache/packing.py``) and unpacked here as they are read. The cache
stage writes through :func:`write_layout`; every reader opens through :class:`CacheSplit`
(numpy, memory-mapped copy-on-write: pages are read on first touch) and checks what it
relies on with :meth:`Layout.require`. ``cpbp.data.cache`` wraps this as torch tensors;
nothing else knows the file names.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from womd_tools.cache.layout import (
    AGENT_CHANNELS,
    PLAN_CHANNELS,
    ROUTE_CHANNELS,
    ArraySpec,
)
from womd_tools.cache.packing import PACKED, unpack_routes
from womd_tools.cache.window import WindowSettings
from womd_tools.errors import ConfigError, WomdError
from womd_tools.io.atomic import write_bytes_atomically
from womd_tools.synth.files import check_agrees
from womd_tools.timing import STEP_S

LAYOUT_FILE = "layout.json"
INDEX_FILE = "index.parquet"  # per shard: scenario_id and window_index of each row
LAYOUT_VERSION = 5  # 2: time step, history / future lengths; 3: window stride; 4: files;
# 5: the windows and maps settings (``settings``)


class CacheError(WomdError, ValueError):
    """A cache folder that is missing, ambiguous, damaged or does not match its layout."""


@dataclass(frozen=True, slots=True)
class Layout:
    config_hash: str
    arrays: dict[str, ArraySpec]  # what readers get, per window
    files: dict[str, ArraySpec]  # what a shard folder holds (``packing.stored_layout``)
    # the settings the arrays were built with: a window built from them in memory
    # (:func:`womd_tools.cache.window.build_windows`) is one this cache would hold
    settings: WindowSettings
    time_step_s: float = STEP_S
    frame: str = "AV at the current step: x forward, y left; headings relative to the AV"

    # the file writes these three for readers without this code; here they are the settings'
    @property
    def history_steps(self) -> int:
        return self.settings.windows.history_steps

    @property
    def future_steps(self) -> int:
        return self.settings.windows.future_steps

    @property
    def window_stride(self) -> int:
        return self.settings.windows.stride

    @classmethod
    def read(cls, folder: Path) -> Layout:
        path = folder / LAYOUT_FILE
        try:
            raw = json.loads(path.read_text())
            if raw.get("version") != LAYOUT_VERSION:
                raise KeyError(f"version {raw.get('version')} (this code reads {LAYOUT_VERSION})")
            arrays, files = (
                {
                    a["name"]: ArraySpec(
                        a["name"],
                        tuple(a["shape"]),
                        a["dtype"],
                        tuple(a["channels"]),
                        a["doc"],
                        a["per"],
                    )
                    for a in raw[key]
                }
                for key in ("arrays", "files")
            )
            layout = cls(
                raw["config_hash"],
                arrays,
                files,
                WindowSettings.of(raw["settings"], str(path)),
                float(raw["time_step_s"]),
                raw["frame"],
            )
        except (OSError, ValueError, KeyError, TypeError, ConfigError) as err:
            raise CacheError(
                f"{path}: unreadable layout ({err}); rebuild with womd-prep stage=cache force=true"
            ) from err
        layout._check_channels(path)
        return layout

    def check_world(self, world_folder: Path) -> None:
        """Refuses, in one line, a synthetic world made for other windows than these
        (:func:`womd_tools.synth.files.check_agrees`)."""
        check_agrees(world_folder, self.settings.windows, "cache")

    def current_step(self, window_index: int) -> int:
        """The scenario step that is window ``window_index``'s current step."""
        return self.history_steps - 1 + self.window_stride * window_index

    def write(self, folder: Path) -> None:
        raw = {
            "version": LAYOUT_VERSION,
            "config_hash": self.config_hash,
            "frame": self.frame,
            "time_step_s": self.time_step_s,
            "history_steps": self.history_steps,
            "future_steps": self.future_steps,
            "window_stride": self.window_stride,
            "settings": self.settings.record(),
            "arrays": [asdict(spec) for spec in self.arrays.values()],
            "files": [asdict(spec) for spec in self.files.values()],
        }
        folder.mkdir(parents=True, exist_ok=True)
        write_bytes_atomically(folder / LAYOUT_FILE, json.dumps(raw, indent=1).encode())

    def _check_channels(self, path: Path) -> None:
        """The channel names this code indexes by enum must be the file's, in order."""
        expected = {
            "agent_history": AGENT_CHANNELS,
            "agent_future": AGENT_CHANNELS,
            "routes": ROUTE_CHANNELS,
            "plan_target": PLAN_CHANNELS,
        }
        for name, channels in expected.items():
            spec = self.arrays.get(name)
            if spec is None or spec.channels != channels:
                found = None if spec is None else spec.channels
                raise CacheError(f"{path}: {name} channels {found}, this code reads {channels}")

    def require(
        self,
        *,
        future_steps: int | None = None,
        time_step_s: float | None = None,
        route_spacing_m: float | None = None,
        max_routes: int | None = None,
    ) -> None:
        """Refuses, in one line, a consumer whose horizon, time step or routes (waypoint
        spacing, routes per agent) are not the cache's."""
        routes = self.settings.maps.routes
        for name, wanted, held in (
            ("route waypoint spacing (m)", route_spacing_m, routes.spacing_m),
            ("routes per agent", max_routes, routes.max_routes),
        ):
            if wanted is not None and abs(wanted - held) > 1e-9:
                raise CacheError(
                    f"cache {self.config_hash} has a {name} of {held}; this consumer "
                    f"expects {wanted}"
                )
        if future_steps is not None and future_steps != self.future_steps:
            raise CacheError(
                f"cache {self.config_hash} holds T_f = {self.future_steps} future steps; "
                f"this consumer expects {future_steps}"
            )
        if time_step_s is not None and abs(time_step_s - self.time_step_s) > 1e-9:
            raise CacheError(
                f"cache {self.config_hash} has a time step of {self.time_step_s} s; "
                f"this consumer expects {time_step_s} s"
            )


def cache_dir(out: Path | str, config_hash: str | None = None) -> Path:
    """``<out>/cache/<config_hash>``; the hash may be left out when only one cache this code
    reads exists (one an older version built, left beside a rebuilt one, does not count)."""
    root = Path(out) / "cache"
    if config_hash is not None:
        folder = root / config_hash
        if not (folder / LAYOUT_FILE).is_file():
            raise CacheError(f"{folder}: no {LAYOUT_FILE}; run womd-prep stage=cache")
        return folder
    found = sorted(p.parent for p in root.glob(f"*/{LAYOUT_FILE}"))
    if not found:
        raise CacheError(f"{root}: no cache; run womd-prep stage=cache (or a job that does)")
    readable = [p for p in found if _layout_version(p) == LAYOUT_VERSION]
    if not readable:
        raise CacheError(
            f"{root}: its cache was built by an older version of this code (layout "
            f"{_layout_version(found[0])}, this code reads {LAYOUT_VERSION}); rerun the "
            "womd-prep job that built it (the new cache is built beside the old one)"
        )
    if len(readable) > 1:
        names = ", ".join(p.name for p in readable)
        raise CacheError(f"{root} holds caches of several configs ({names}); name one")
    return readable[0]


def _layout_version(folder: Path) -> object:
    try:
        return json.loads((folder / LAYOUT_FILE).read_text()).get("version")
    except (OSError, ValueError, AttributeError):
        return None


# The manifest records every cache file's size, so a rerun redoes a damaged shard.
REBUILD = "rerun the womd-prep job that built the cache (it redoes damaged shards)"


class CacheSplit:
    """All windows of one split of one cache, in shard-name order, as numpy arrays."""

    def __init__(self, folder: Path | str, split: str) -> None:
        self.folder = Path(folder)
        self.split = split
        self.layout = Layout.read(self.folder)
        shards = sorted(
            p
            for p in (self.folder / f"split={split}").glob("*")
            if p.is_dir() and not p.name.startswith(".")  # a shard being written
        )
        self.shards: list[dict[str, np.ndarray]] = [self._open(p) for p in shards]
        self.shard_names = [p.name for p in shards]
        per_window = next(n for n, spec in self.layout.files.items() if spec.per == "window")
        sizes = [len(s[per_window]) for s in self.shards]
        self.offsets = np.concatenate([[0], np.cumsum(sizes, dtype=np.int64)])

    def _open(self, shard: Path) -> dict[str, np.ndarray]:
        files = {}
        for name, spec in self.layout.files.items():
            path = shard / f"{name}.npy"
            if not path.is_file():
                raise CacheError(f"{path}: missing; {REBUILD}")
            try:
                array = np.load(path, mmap_mode="c", allow_pickle=False)
            except (OSError, ValueError) as err:
                raise CacheError(f"{path}: damaged ({err}); {REBUILD}") from err
            if array.shape[1:] != spec.shape or array.dtype != np.dtype(spec.dtype):
                raise CacheError(
                    f"{path}: {array.dtype}{array.shape[1:]} per {spec.per}, layout says "
                    f"{spec.dtype}{spec.shape}"
                )
            files[name] = array
        return files

    def _arrays(
        self, shard: dict[str, np.ndarray], rows: np.ndarray | int
    ) -> dict[str, np.ndarray]:
        """The reader's arrays of ``rows`` of one shard, the routes unpacked."""
        slot = np.asarray(shard["route_slot"][rows])
        if slot.size and not -1 <= int(slot.min()) <= int(slot.max()) < len(shard["route_points"]):
            raise CacheError(f"{self.folder}: a route_slot.npy points past its routes; {REBUILD}")
        routes, valid = unpack_routes(
            slot, shard["route_points"], shard["route_flags"], shard["route_length"]
        )
        unpacked = {"routes": routes, "routes_valid": valid}
        return {
            name: unpacked[name] if name in PACKED else shard[name][rows, ...]
            for name in self.layout.arrays
        }

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def _locate(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if index.size and (index.min() < 0 or index.max() >= len(self)):
            raise IndexError(f"window index out of range 0..{len(self) - 1} in split {self.split}")
        shard = np.searchsorted(self.offsets, index, side="right") - 1
        return shard, index - self.offsets[shard]

    def keys(self) -> list[tuple[str, int]]:
        """``(scenario_id, window_index)`` of every window, in row order (``index.parquet``)."""
        import pyarrow.parquet as pq

        keys: list[tuple[str, int]] = []
        for name in self.shard_names:
            table = pq.read_table(self.folder / f"split={self.split}" / name / INDEX_FILE)
            ids, index = table.column("scenario_id"), table.column("window_index")
            keys += zip(ids.to_pylist(), index.to_pylist(), strict=True)
        return keys

    def _empty(self, name: str) -> np.ndarray:
        spec = self.layout.arrays[name]
        return np.zeros((0, *spec.shape), spec.dtype)

    def array(self, name: str) -> np.ndarray:
        """One array of every window of the split (only that array's files are read)."""
        if not self.shards:
            return self._empty(name)
        if name in PACKED:
            every = [self._arrays(s, np.arange(len(s["route_slot"])))[name] for s in self.shards]
            return np.concatenate(every)
        return np.concatenate([shard[name] for shard in self.shards])

    def window(self, i: int) -> dict[str, np.ndarray]:
        """Window ``i``: views of the mapped files (no copy), the unpacked routes aside."""
        shard, row = self._locate(np.asarray([i]))
        return self._arrays(self.shards[int(shard[0])], int(row[0]))

    def rows(self, indices: np.ndarray | list[int]) -> dict[str, np.ndarray]:
        """Windows ``indices`` stacked along a new first axis, in the order given: one fancy
        index per shard, written into place, no Python loop per window."""
        index = np.asarray(indices, dtype=np.int64)
        shard, row = self._locate(index)
        touched = np.unique(shard).tolist()
        if len(touched) == 1:  # the usual batch of a small cache: already in order
            return self._arrays(self.shards[touched[0]], row)
        out = {
            name: np.empty((index.size, *spec.shape), spec.dtype)
            for name, spec in self.layout.arrays.items()
        }
        for s in touched:
            at = np.flatnonzero(shard == s)
            for name, array in self._arrays(self.shards[s], row[at]).items():
                out[name][at] = array
        return out
