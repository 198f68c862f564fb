"""Writing one shard's cache arrays from its windows and maps tables, and the cache's
``layout.json``.

Arrays are built from batches of windows and written into preallocated ``.npy`` files (the
bytes ``np.save`` writes), so memory stays bounded by a batch, not by the shard.
"""

from __future__ import annotations

import io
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


def index_schema(windows_schema: pa.Schema) -> pa.Schema:
    """``index.parquet``'s schema: the windows table's key columns, with its metadata."""
    fields = [windows_schema.field("scenario_id"), windows_schema.field("window_index")]
    return pa.schema(fields, metadata=windows_schema.metadata)


class SplitArrays:
    """One shard split's cache arrays and index, written into ``folder`` as windows arrive
    (from the scenario pass's rows in memory, or batch by batch from the tables).

    Windows are built in batches of at least :data:`BATCH_WINDOWS` (routes packed,
    ``womd_tools/cache/packing.py``) and appended to ``.npy`` files, whose headers get the
    row counts at :meth:`close`; so memory stays bounded by a batch, not by the shard, and
    the shard's size need not be known first.
    """

    def __init__(self, folder: Path, w: WindowConfig, m: MapConfig) -> None:
        self.folder, self.w, self.m = folder, w, m
        self.specs = {spec.name: spec for spec in stored_layout(w, m)}
        self.files: dict[str, _NpyRows] = {}
        self.pending: list[tuple[pa.Table, pa.Table]] = []
        self.index: list[pa.Table] = []
        self.windows = self.routes = 0

    def add(self, windows: pa.Table, maps: pa.Table) -> None:
        """Windows rows and the maps rows of the same windows, in the same order."""
        if windows.num_rows == 0:
            return
        self.pending.append((windows, maps))
        self.index.append(windows.select(["scenario_id", "window_index"]))
        if sum(t.num_rows for t, _ in self.pending) >= BATCH_WINDOWS:
            self._build()

    def _build(self) -> None:
        if not self.pending:
            return
        windows = pa.concat_tables([t for t, _ in self.pending])
        maps = pa.concat_tables([t for _, t in self.pending])
        self.pending = []
        arrays = build_arrays(windows, maps, self.w, self.m)
        arrays |= pack_routes(arrays.pop("routes"), arrays.pop("routes_valid"), self.routes)
        self.routes += len(arrays["route_length"])
        self.windows += windows.num_rows
        for name, array in arrays.items():
            if name not in self.files:
                self.files[name] = _NpyRows(self.folder / f"{name}.npy", array.dtype)
            self.files[name].append(array)
            faults.checkpoint("cache_array")

    def close(self, index_schema: pa.Schema) -> tuple[int, int]:
        """Completes the files and writes ``index.parquet`` (in ``index_schema``, that of the
        windows table's file); returns the windows and routes written."""
        self._build()
        for rows in self.files.values():
            rows.close()
        if not self.files:  # a split with no windows: empty files of the layout's shapes
            for spec in self.specs.values():
                np.save(self.folder / f"{spec.name}.npy", np.zeros((0, *spec.shape), spec.dtype))
        if not self.index:
            index = index_schema.empty_table()
        else:
            index = pa.concat_tables(self.index)
            if index.schema.equals(index_schema):  # the rows' own types: set the metadata
                index = index.replace_schema_metadata(index_schema.metadata)
            else:
                index = index.cast(index_schema)
        pq.write_table(index, self.folder / INDEX_FILE)
        return self.windows, self.routes

    def abort(self) -> None:
        for rows in self.files.values():
            rows.file.close()


class _NpyRows:
    """A ``.npy`` file whose rows are appended in order: the header ``np.save`` writes,
    given its row count at :meth:`close`. numpy pads every header for a first axis of up to
    21 digits (``GROWTH_AXIS_MAX_DIGITS``), so the count fits in place. Written this way
    rather than memory-mapped, the pages do not stay in the worker's resident set."""

    def __init__(self, path: Path, dtype: np.dtype) -> None:
        self.dtype = dtype
        self.file: BinaryIO = path.open("wb")
        self.rows = self.reserved = 0
        self.row_shape: tuple[int, ...] = ()

    def _header(self) -> bytes:
        header = {
            "descr": np.lib.format.dtype_to_descr(self.dtype),
            "fortran_order": False,
            "shape": (self.rows, *self.row_shape),
        }
        buffer = io.BytesIO()
        np.lib.format.write_array_header_1_0(buffer, header)
        return buffer.getvalue()

    def append(self, array: np.ndarray) -> None:
        if self.file.tell() == 0:
            self.row_shape = array.shape[1:]
            self.reserved = self.file.write(self._header())  # 0 rows: as long as any count
        self.file.write(np.ascontiguousarray(array, self.dtype).tobytes())
        self.rows += array.shape[0]

    def close(self) -> None:
        header = self._header()
        if len(header) != self.reserved:
            self.file.close()
            raise RuntimeError(f"{self.file.name}: the row count does not fit the header")
        self.file.seek(0)
        self.file.write(header)
        self.file.close()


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
        return _arrays_into(SplitArrays(folder, w, m), windows_parquet, maps_parquet, where)


def _arrays_into(
    arrays: SplitArrays,
    windows_parquet: pq.ParquetFile,
    maps_parquet: pq.ParquetFile,
    where: str,
) -> int:
    """Batch by batch from the tables, checked against their row counts."""
    total = int(windows_parquet.metadata.num_rows)
    routes_total = int(column(maps_parquet.read(columns=["route_count"]), "route_count").sum())
    batches = zip(
        windows_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        maps_parquet.iter_batches(batch_size=BATCH_WINDOWS),
        strict=False,
    )
    maps_whole: pa.Table | None = None  # only when the maps rows come in another order
    try:
        for windows_batch, maps_batch in batches:
            windows = pa.Table.from_batches([windows_batch])
            maps = pa.Table.from_batches([maps_batch])
            if not same_windows(windows, maps):
                maps_whole = maps_whole if maps_whole is not None else maps_parquet.read()
                maps = maps_whole
            arrays.add(windows, maps)
        written = arrays.close(index_schema(windows_parquet.schema_arrow))
    except BaseException:
        arrays.abort()
        raise
    if written != (total, routes_total):
        raise InputError(
            f"{where}: {written[0]} windows and {written[1]} routes read, the tables say "
            f"{total} and {routes_total}"
        )
    return total


def write_cache_layout(root: Path, config_hash: str, w: WindowConfig, m: MapConfig) -> None:
    """``<root>/layout.json``: every array's name, shape, dtype and channels."""
    specs = cache_layout(w, m)
    Layout(
        config_hash=config_hash,
        arrays={spec.name: spec for spec in specs},
        files={spec.name: spec for spec in stored_layout(w, m)},
        settings=WindowSettings(w, m),
    ).write(root)
