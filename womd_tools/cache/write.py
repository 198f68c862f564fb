"""Writing one shard's cache arrays from its windows and maps tables, and the cache's
``layout.json``.

Arrays are built from batches of windows and written into preallocated ``.npy`` files (the
bytes ``np.save`` writes), so memory stays bounded by a batch, not by the shard.
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import BinaryIO

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from womd_tools import faults
from womd_tools.cache.build import build_arrays, column, same_windows
from womd_tools.cache.layout import cache_layout
from womd_tools.cache.packing import pack_routes, stored_layout
from womd_tools.cache.store import INDEX_FILE, Layout
from womd_tools.cache.window import WindowSettings
from womd_tools.errors import InputError
from womd_tools.io.output import Output
from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig

BATCH_WINDOWS = 16  # windows per batch: building takes ~2 MB of arrays per window


def write_arrays(
    folder: Path, tables: Output, windows_name: str, maps_name: str, w: WindowConfig, m: MapConfig
) -> int:
    """One shard split's arrays and index into ``folder`` from its windows and maps tables
    (local or in a bucket), which are closed after; returns the windows."""
    with (
        pq.ParquetFile(tables.path(windows_name), filesystem=tables.fs) as windows_parquet,
        pq.ParquetFile(tables.path(maps_name), filesystem=tables.fs) as maps_parquet,
    ):
        where = tables.uri(windows_name)
        return _arrays_into(folder, windows_parquet, maps_parquet, where, w, m)


def _arrays_into(
    folder: Path,
    windows_parquet: pq.ParquetFile,
    maps_parquet: pq.ParquetFile,
    where: str,
    w: WindowConfig,
    m: MapConfig,
) -> int:
    """Batch by batch (routes packed, ``womd_tools/cache/packing.py``)."""
    total = int(windows_parquet.metadata.num_rows)
    routes_total = int(column(maps_parquet.read(columns=["route_count"]), "route_count").sum())
    specs = {spec.name: spec for spec in stored_layout(w, m)}
    batches = zip(
        windows_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        maps_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        strict=False,
    )
    maps_whole: pa.Table | None = None  # only when the maps rows come in another order
    with ExitStack() as files:
        streams: dict[str, BinaryIO] = {}
        row = routes = 0
        for windows_batch, maps_batch in batches:
            windows = pa.Table.from_batches([windows_batch])
            maps = pa.Table.from_batches([maps_batch])
            if not same_windows(windows, maps):
                maps_whole = maps_whole if maps_whole is not None else maps_parquet.read()
                maps = maps_whole
            arrays = build_arrays(windows, maps, w, m)
            arrays |= pack_routes(arrays.pop("routes"), arrays.pop("routes_valid"), routes)
            routes += len(arrays["route_length"])
            for name, array in arrays.items():
                if name not in streams:
                    rows = routes_total if specs[name].per == "route" else total
                    streams[name] = files.enter_context(
                        _npy_stream(folder / f"{name}.npy", array.dtype, (rows, *array.shape[1:]))
                    )
                streams[name].write(np.ascontiguousarray(array).tobytes())
                faults.checkpoint("cache_array")
            row += windows.num_rows
        if (row, routes) != (total, routes_total):
            raise InputError(
                f"{where}: {row} windows and {routes} routes read, the tables say {total} "
                f"and {routes_total}"
            )
    if not streams:  # a split file with no windows: empty files of the layout's shapes
        for spec in specs.values():
            np.save(folder / f"{spec.name}.npy", np.zeros((0, *spec.shape), spec.dtype))
    index = windows_parquet.read(columns=["scenario_id", "window_index"])
    pq.write_table(index, folder / INDEX_FILE)
    return total


def _npy_stream(path: Path, dtype: np.dtype, shape: tuple[int, ...]) -> BinaryIO:
    """A ``.npy`` file opened for its rows to be appended in order: the header ``np.save``
    writes for an array of ``shape``, then the caller's bytes. Written this way rather
    than memory-mapped, the pages do not stay in the worker's resident set."""
    f = path.open("wb")
    header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(f, header)
    return f


def write_cache_layout(root: Path, config_hash: str, w: WindowConfig, m: MapConfig) -> None:
    """``<root>/layout.json``: every array's name, shape, dtype and channels."""
    specs = cache_layout(w, m)
    Layout(
        config_hash=config_hash,
        arrays={spec.name: spec for spec in specs},
        files={spec.name: spec for spec in stored_layout(w, m)},
        settings=WindowSettings(w, m),
    ).write(root)
