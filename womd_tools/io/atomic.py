"""Write-then-rename, so that no partial file is ever visible under its final name (on this
machine's filesystem; object stores, which have no rename, are in ``io/output.py``).

A temporary is a hidden sibling named ``.<final name>.womd-<pid>-<8 hex>.tmp``: hidden, so
readers that skip dot-files never see it; ending in ``.tmp``, so an analyst's glob on
``*.parquet`` never matches it; and carrying the writer's pid and a random tag, so that
concurrent writers never share a name and cleanup removes this project's temporaries only,
never a user's ``.tmp-something``.
"""

from __future__ import annotations

import os
import re
import shutil
import uuid
from collections.abc import Callable, Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from womd_tools import faults

_TEMPORARY = re.compile(r"^\..+\.womd-(?P<pid>\d+)-[0-9a-f]{8}\.tmp$")


def temporary_name(final: Path) -> Path:
    """A hidden sibling of ``final``, unique to this process and call."""
    return final.with_name(f".{final.name}.womd-{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")


def is_temporary(name: str) -> bool:
    """Whether a file name is one :func:`temporary_name` makes."""
    return _TEMPORARY.match(name) is not None


def write_atomically(final: Path, write: Callable[[Path], None]) -> None:
    """Calls ``write(tmp)`` and renames ``tmp`` to ``final`` only once it returned."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_name(final)
    try:
        write(tmp)
        faults.checkpoint("before_rename")
        tmp.replace(final)
    finally:
        remove_path(tmp)


def write_bytes_atomically(final: Path, data: bytes) -> None:
    def write(tmp: Path) -> None:
        tmp.write_bytes(data)

    write_atomically(final, write)


def dictionary_columns(schema: pa.Schema) -> list[str]:
    """The columns worth dictionary-encoding: all but floating point ones (lists of them
    included). Positions and headings hardly repeat, so a dictionary of them only costs
    time and bytes (figures in ``bench/README.md``, ``bench/prep.py``)."""

    def floating(kind: pa.DataType) -> bool:
        while pa.types.is_list(kind) or pa.types.is_large_list(kind):
            kind = kind.value_type
        return bool(pa.types.is_floating(kind))

    return [f.name for f in schema if not floating(f.type)]


class ParquetStream:
    """A Parquet file built from batches of rows in bounded memory and made visible whole:
    rows are written in row groups of ``row_group_size`` as they come (the same bytes as
    writing the whole table at once). On this machine's filesystem (``filesystem`` None)
    they go to a temporary that :meth:`commit` renames to ``final``; in an object store
    (``filesystem`` given; ``final`` a name unique to the attempt, ``io/output.py``) they
    upload straight to ``final``, which appears when :meth:`commit` completes the upload.
    :meth:`abort` (or an exception inside ``with``) leaves nothing under ``final``."""

    def __init__(
        self,
        final: Path | str,
        schema: pa.Schema,
        *,
        compression: str,
        compression_level: int | None,
        row_group_size: int,
        filesystem: pafs.FileSystem | None = None,
    ) -> None:
        if row_group_size < 1:
            raise ValueError(f"row_group_size must be at least 1, got {row_group_size}")
        self.final, self.schema, self.rows = final, schema, 0
        self._fs = filesystem
        self._options = {
            "compression": compression,
            "compression_level": compression_level,
            "use_dictionary": dictionary_columns(schema),
        }
        self._group = row_group_size
        self._pending: list[pa.Table] = []
        self._pending_rows = 0
        self._tmp: Path | None = None
        self._sink: pa.NativeFile | None = None  # the upload, in an object store
        self._writer: pq.ParquetWriter | None = None

    def append(self, table: pa.Table) -> None:
        if table.schema.equals(self.schema):  # the usual case; a cast of nested lists costs
            table = table.replace_schema_metadata(self.schema.metadata)
        else:
            table = table.cast(self.schema)
        self._pending.append(table)
        self._pending_rows += table.num_rows
        self.rows += table.num_rows
        if self._pending_rows >= self._group:
            self._flush(final=False)

    def _open(self) -> pq.ParquetWriter:
        if self._fs is not None:
            self._sink = self._fs.open_output_stream(str(self.final))
            return pq.ParquetWriter(self._sink, self.schema, **self._options)
        final = Path(self.final)
        final.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = temporary_name(final)
        return pq.ParquetWriter(self._tmp, self.schema, **self._options)

    def _flush(self, *, final: bool) -> None:
        table = pa.concat_tables(self._pending) if self._pending else self.schema.empty_table()
        whole = table.num_rows if final else table.num_rows - table.num_rows % self._group
        if self._writer is None:
            self._writer = self._open()
        for start in range(0, max(whole, 1 if final else 0), self._group):
            self._writer.write_table(table.slice(start, min(self._group, whole - start)))
            faults.checkpoint("parquet_row_group")
        rest = table.slice(whole)
        self._pending, self._pending_rows = ([rest] if rest.num_rows else []), rest.num_rows

    def commit(self) -> int:
        """Writes what is pending and makes the file visible under ``final``; its rows."""
        self._flush(final=True)
        assert self._writer is not None
        self._writer.close()
        faults.checkpoint("before_rename")
        if self._sink is not None:
            self._sink.close()  # the upload completes: the object appears whole
        else:
            assert self._tmp is not None
            self._tmp.replace(self.final)
        self._writer = self._tmp = self._sink = None
        return self.rows

    def abort(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._tmp is not None:
            remove_path(self._tmp)
        if self._sink is not None:
            # pyarrow cannot abandon an upload, so it completes and is deleted at once; a
            # worker killed before this never completes it, and nothing appears
            self._sink.close()
            assert self._fs is not None
            self._fs.delete_file(str(self.final))
        self._writer = self._tmp = self._sink = None

    def __enter__(self) -> ParquetStream:
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()  # after commit() there is nothing left to remove


def write_parquet_atomically(
    final: Path | str,
    table: pa.Table,
    *,
    compression: str,
    compression_level: int | None,
    row_group_size: int,
    filesystem: pafs.FileSystem | None = None,
) -> None:
    with ParquetStream(
        final,
        table.schema,
        compression=compression,
        compression_level=compression_level,
        row_group_size=row_group_size,
        filesystem=filesystem,
    ) as stream:
        stream.append(table)
        stream.commit()


def remove_path(path: Path) -> None:
    """Removes a file or a folder (a cache shard being filled) if it is there."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def remove_temporaries(roots: Iterable[Path], *, shallow: Iterable[Path] = ()) -> int:
    """Deletes the temporaries a killed job left under ``roots`` (and directly in the
    ``shallow`` folders): this project's names only; anything else, hidden or not, is the
    user's and stays. Returns how many."""
    removed = 0
    for top in shallow:
        if top.is_dir():
            for path in top.iterdir():
                if is_temporary(path.name):
                    remove_path(path)
                    removed += 1
    for root in roots:
        if not root.is_dir():
            continue
        for folder, dirs, files in os.walk(root):
            for name in [*files, *dirs]:
                if is_temporary(name):
                    remove_path(Path(folder) / name)
                    removed += 1
            dirs[:] = [d for d in dirs if not is_temporary(d)]
    return removed
