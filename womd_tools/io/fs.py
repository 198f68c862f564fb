"""One way to name files: a local path or a ``pyarrow.fs`` URI (``gs://``, ``s3://``, ...).

Everything that opens a file goes through :func:`resolve`, so a test with a local
``pyarrow.fs`` filesystem exercises the same code path as a bucket.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pyarrow as pa
import pyarrow.fs as pafs

from womd_tools.errors import InputError

PathLike = str | os.PathLike[str]

# WOMD's names (``training.tfrecord-00000-of-01000``), single files (``x.tfrecord``,
# ``x.tfrecords``) and their gzip forms; not sidecars such as ``x.tfrecord.json``.
_TFRECORD_NAME = re.compile(r"^[^.].*\.tfrecords?(-\d+-of-\d+)?(\.gz|\.gzip)?$")
# Files a glob may match beside the shards that are never records.
_SIDECAR_SUFFIXES = frozenset(
    [".json", ".md5", ".sha1", ".sha256", ".crc", ".md", ".txt", ".yaml", ".parquet", ".npy"]
)


def is_tfrecord_name(name: str) -> bool:
    """Whether a folder's file counts as a TFRecord shard (a folder input takes these)."""
    return _TFRECORD_NAME.match(name) is not None


def is_glob_candidate(name: str) -> bool:
    """Whether a file a glob matched is taken as an input: not hidden (temporaries,
    editors' files), not a known sidecar (checksums, notes, JSON)."""
    return not name.startswith(".") and Path(name).suffix.lower() not in _SIDECAR_SUFFIXES


def resolve(
    path: PathLike, filesystem: pafs.FileSystem | None = None
) -> tuple[pafs.FileSystem, str]:
    """Returns the filesystem and the path within it.

    Args:
        path: a local path, or a URI with a scheme that ``pyarrow.fs`` knows.
        filesystem: when given, ``path`` is taken as a path inside it, as is.
    """
    text = os.fspath(path)
    if filesystem is not None:
        return filesystem, text
    if "://" in text:
        try:
            fs, inner = pafs.FileSystem.from_uri(text)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as err:
            raise InputError(f"{text}: not a filesystem URI pyarrow can open: {err}") from err
        return fs, inner
    return pafs.LocalFileSystem(), str(Path(text).absolute())


def open_input_file(path: PathLike, filesystem: pafs.FileSystem | None = None) -> pa.NativeFile:
    """Opens a file for random-access reading; raises :class:`InputError` if it cannot."""
    fs, inner = resolve(path, filesystem)
    info = fs.get_file_info(inner)
    if info.type == pafs.FileType.NotFound:
        raise InputError(f"{os.fspath(path)}: no such file")
    if info.type != pafs.FileType.File:
        raise InputError(f"{os.fspath(path)}: not a regular file ({info.type.name})")
    try:
        return fs.open_input_file(inner)
    except OSError as err:
        raise InputError(f"{os.fspath(path)}: cannot open for reading: {err}") from err


def open_output_stream(path: PathLike, filesystem: pafs.FileSystem | None = None) -> pa.NativeFile:
    """Opens a file for writing, creating parent directories on local filesystems."""
    fs, inner = resolve(path, filesystem)
    parent = inner.rsplit("/", 1)[0]
    if parent and parent != inner:
        fs.create_dir(parent, recursive=True)
    return fs.open_output_stream(inner)


def list_tfrecords(spec: str) -> list[str]:
    """The files ``spec`` names, as URIs or local paths like ``spec``: a file, a folder
    (its TFRecord shards, :func:`is_tfrecord_name`) or a glob on the file name
    (:func:`is_glob_candidate`), sorted."""
    import fnmatch

    fs, path = resolve(spec)
    scheme = spec.split("://", 1)[0] + "://" if "://" in spec else ""

    def named(inner: str) -> str:
        if not scheme:
            return inner
        return f"{scheme}{inner.removeprefix('/')}" if scheme != "file://" else f"file://{inner}"

    parent, _, pattern = path.rpartition("/")
    if any(c in pattern for c in "*?["):
        infos = fs.get_file_info(pafs.FileSelector(parent or "/", allow_not_found=True))
        names = [
            i.path
            for i in infos
            if i.is_file
            and fnmatch.fnmatch(i.base_name, pattern)
            and is_glob_candidate(i.base_name)
        ]
        return sorted(named(n) for n in names)
    info = fs.get_file_info(path)
    if info.type == pafs.FileType.File:
        return [spec]
    if info.type == pafs.FileType.Directory:
        infos = fs.get_file_info(pafs.FileSelector(path))
        return sorted(named(i.path) for i in infos if i.is_file and is_tfrecord_name(i.base_name))
    return []


def file_identity(spec: str) -> tuple[int, int]:
    """Size and modification time (ns; 0 where the store keeps none) of a file."""
    fs, path = resolve(spec)
    info = fs.get_file_info(path)
    if info.type != pafs.FileType.File:
        raise InputError(f"{spec}: no such file")
    mtime = info.mtime_ns if info.mtime_ns is not None else 0
    return int(info.size or 0), int(mtime)
