"""Write-then-rename, so that no partial file is ever visible under its final name."""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from womd_tools import faults

TMP_PREFIX = ".tmp-"


def temporary_name(final: Path) -> Path:
    """A hidden sibling of ``final``; readers that skip dot-files never see it."""
    return final.with_name(f"{TMP_PREFIX}{os.getpid()}-{uuid.uuid4().hex[:8]}-{final.name}")


def write_atomically(final: Path, write: Callable[[Path], None]) -> None:
    """Calls ``write(tmp)`` and renames ``tmp`` to ``final`` only once it returned."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(final)
    try:
        write(tmp)
        faults.checkpoint("before_rename")
        tmp.replace(final)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_bytes_atomically(final: Path, data: bytes) -> None:
    def write(tmp: Path) -> None:
        tmp.write_bytes(data)

    write_atomically(final, write)


def write_parquet_atomically(
    final: Path, table: pa.Table, *, compression: str, compression_level: int, row_group_size: int
) -> None:
    def write(tmp: Path) -> None:
        with pq.ParquetWriter(
            tmp, table.schema, compression=compression, compression_level=compression_level
        ) as writer:
            for start in range(0, max(table.num_rows, 1), row_group_size):
                writer.write_table(table.slice(start, row_group_size))
                faults.checkpoint("parquet_row_group")

    write_atomically(final, write)


def remove_temporaries(root: Path) -> int:
    """Deletes temporaries a killed job left behind under ``root``; returns how many."""
    removed = 0
    # Deepest first, so that a temporary folder's own contents go before it.
    for path in sorted(root.rglob(f"{TMP_PREFIX}*"), key=lambda p: len(p.parts), reverse=True):
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)  # a cache shard folder a killed job was filling
        else:
            path.unlink(missing_ok=True)
        removed += 1
    return removed
