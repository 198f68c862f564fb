"""Where a job writes: a local folder, or a prefix in an object store (``s3://``, ``gs://``).

Both keep one promise: a reader never sees part of a file under a name it would read. They
keep it differently, because object stores have no rename:

- **a local folder** (a path or ``file://``) writes each file to a hidden temporary and
  renames it into place (``io/atomic.py``); a shard's files keep fixed names;
- **an object store** writes each file once, directly under its final name, which it makes
  unique to the attempt (``<shard>-<8 hex>.parquet``): an object appears whole when its
  upload completes, and an upload a killed worker never finished never appears at all. The
  shard's manifest entry, one object written last, is the commit: readers take the files
  the entries list (``jobs/manifest.committed_files``), and the next run deletes the files of
  attempts that never committed (``jobs/manifest.collect_garbage``).

Paths inside an :class:`Output` are relative, ``/``-separated (``windows/split=train/x.parquet``).
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.fs as pafs

from womd_tools.errors import ConfigError
from womd_tools.io.atomic import (
    ParquetStream,
    remove_path,
    write_bytes_atomically,
    write_parquet_atomically,
)


@dataclass(frozen=True)
class Output:
    """The root of a job's outputs. Build one with :meth:`of`."""

    spec: str  # as the user wrote it, for messages
    fs: pafs.FileSystem
    root: str  # the root's path inside ``fs``, no trailing slash
    local: Path | None  # the folder, when the outputs are on this machine's filesystem

    @classmethod
    def of(cls, spec: str | os.PathLike[str] | Output) -> Output:
        if isinstance(spec, Output):
            return spec
        text = os.fspath(spec)
        if "://" not in text or text.startswith("file://"):
            folder = Path(text.removeprefix("file://"))
            return cls(text, pafs.LocalFileSystem(), str(folder.absolute()), folder)
        try:
            fs, inner = pafs.FileSystem.from_uri(text)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError, OSError) as err:
            raise ConfigError(f"out={text}: not a store pyarrow.fs can open: {err}") from err
        inner = inner.rstrip("/")
        if "/" not in inner:
            raise ConfigError(f"out={text}: give a prefix inside the bucket (s3://bucket/name)")
        return cls(text, fs, inner, None)

    @property
    def renames(self) -> bool:
        """Whether files appear by rename (local) rather than under attempt names."""
        return self.local is not None

    def __str__(self) -> str:
        return self.spec

    def path(self, relative: str) -> str:
        """The path inside :attr:`fs`."""
        return f"{self.root}/{relative}"

    def uri(self, relative: str) -> str:
        """A name other tools open: a local path, or ``scheme://bucket/...``."""
        if self.local is not None:
            return str(self.local / relative)
        scheme = self.spec.split("://", 1)[0]
        return f"{scheme}://{self.path(relative)}"

    def attempt_tag(self) -> str:
        """What makes an attempt's file names its own: nothing where files are renamed
        into place, ``-<8 hex>`` in an object store."""
        return "" if self.renames else f"-{uuid.uuid4().hex[:8]}"

    def read_bytes(self, relative: str) -> bytes | None:
        """A whole file, or None when there is none."""
        if self.local is not None:
            try:
                return (self.local / relative).read_bytes()
            except FileNotFoundError:
                return None
        try:
            with self.fs.open_input_stream(self.path(relative)) as f:
                data: bytes = f.read()
                return data
        except FileNotFoundError:
            return None

    def write_bytes(self, relative: str, data: bytes) -> None:
        """A whole file, visible whole (rename locally; one upload in a store)."""
        if self.local is not None:
            write_bytes_atomically(self.local / relative, data)
            return
        with self.fs.open_output_stream(self.path(relative)) as f:
            f.write(data)

    def size(self, relative: str) -> int | None:
        """A file's bytes, None when it is not there (or is not a file)."""
        if self.local is not None:
            path = self.local / relative
            return path.stat().st_size if path.is_file() else None
        info = self.fs.get_file_info(self.path(relative))
        return int(info.size or 0) if info.type == pafs.FileType.File else None

    def delete(self, relative: str) -> None:
        """Removes a file or a folder if it is there."""
        if self.local is not None:
            remove_path(self.local / relative)
            return
        info = self.fs.get_file_info(self.path(relative))
        if info.type == pafs.FileType.File:
            self.fs.delete_file(self.path(relative))
        elif info.type == pafs.FileType.Directory:
            self.fs.delete_dir(self.path(relative))

    def _parquet_target(self, relative: str) -> dict[str, Any]:
        """Where the Parquet writers of ``io/atomic.py`` put a file: a local path (they
        rename into place), or a path in the store's filesystem (they upload)."""
        if self.local is not None:
            return {"final": self.local / relative}
        return {"final": self.path(relative), "filesystem": self.fs}

    def parquet_stream(self, relative: str, schema: pa.Schema, **options: Any) -> ParquetStream:
        """A table written in row groups, visible whole once committed."""
        return ParquetStream(schema=schema, **self._parquet_target(relative), **options)

    def write_parquet(self, relative: str, table: pa.Table, **options: Any) -> None:
        write_parquet_atomically(table=table, **self._parquet_target(relative), **options)

    def files(self, prefix: str) -> list[str]:
        """Every file under ``prefix`` (a folder), relative to the root, sorted."""
        selector = pafs.FileSelector(self.path(prefix), recursive=True, allow_not_found=True)
        start = len(self.root) + 1
        return sorted(i.path[start:] for i in self.fs.get_file_info(selector) if i.is_file)


def local_folder(output: Output, what: str) -> Path:
    """The output's folder, for work that needs this machine's filesystem (memory-mapped
    arrays, synthetic worlds); a clear error for a store."""
    if output.local is None:
        raise ConfigError(
            f"out={output.spec}: {what} needs a local out= folder; "
            "for tables in a bucket give them as tables=<bucket prefix> and out=<local folder>"
        )
    return output.local
