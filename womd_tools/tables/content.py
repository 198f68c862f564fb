"""A content hash of a table: equal exactly when two builds hold the same rows.

Row order, file layout, row groups, compression and schema metadata do not count; column
names, types and every value do. Use it to check that two runs (or executors) agree.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pyarrow as pa
import pyarrow.dataset as ds

from womd_tools.io.output import Output


def read_table(root: Path | Output, table: str, files: list[str] | None = None) -> pa.Table:
    """All files of ``<root>/<table>`` with hive partitions as columns (dot-files skipped),
    or only ``files`` (relative to ``root``: what the manifest lists, in a bucket)."""
    output = Output.of(root)
    base = output.path(table)
    dataset = ds.dataset(
        base if files is None else [output.path(f) for f in files],
        filesystem=output.fs,
        format="parquet",
        partitioning="hive",
        partition_base_dir=base,
    )
    return dataset.to_table()


def content_hash(table: pa.Table, sort_keys: list[str]) -> str:
    ordered = table.replace_schema_metadata(None).sort_by([(k, "ascending") for k in sort_keys])
    ordered = ordered.select(sorted(ordered.column_names)).combine_chunks()
    sink = pa.BufferOutputStream()
    with pa.ipc.new_stream(sink, ordered.schema) as writer:
        writer.write_table(ordered)
    return hashlib.sha256(sink.getvalue().to_pybytes()).hexdigest()


def windows_content_hash(root: Path) -> str:
    return content_hash(
        read_table(root, "windows"), ["scenario_id", "source_record", "window_index"]
    )
