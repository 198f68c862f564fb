"""The manifest: one JSON entry per completed shard, written last and atomically.

A shard is done exactly when its entry exists, matches the input's identity and the job's
config hash, and its output files are as the entry recorded them (size always; CRC32C with
``verify=true``, see :func:`damage`); anything else (no entry, a changed input, a missing
or damaged output) means it is redone.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import crc32c
import pyarrow.fs as pafs

from womd_tools import __version__
from womd_tools.errors import InputError
from womd_tools.io.fs import file_identity, open_input_file
from womd_tools.io.output import Output
from womd_tools.jobs.lock import check_lease
from womd_tools.tables.schemas import SPLIT_COLUMN

MANIFEST_DIR = "_manifest"
OutputLike = Output | str | os.PathLike[str]


_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def shard_key(path: str) -> str:
    """A file-name-safe key for an input; data-derived strings never become raw paths.
    A name that had to be changed (``é.tfrecord``) gets a digest of the original, so two
    names never share a key (``_.tfrecord-3f2a…`` and ``_.tfrecord-91c0…``)."""
    original = Path(path).name
    name = _UNSAFE.sub("_", original).lstrip(".") or "shard"
    if name != original:
        name += "-" + hashlib.sha256(original.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return name


@dataclass(frozen=True, slots=True)
class InputIdentity:
    path: str
    size: int
    mtime_ns: int

    @classmethod
    def of(cls, path: str) -> InputIdentity:
        """Local paths and ``pyarrow.fs`` URIs alike."""
        size, mtime_ns = file_identity(path)
        return cls(path=path, size=size, mtime_ns=mtime_ns)


def file_checksum(
    path: str, filesystem: pafs.FileSystem | None = None, chunk: int = 8 << 20
) -> str:
    """CRC32C of the whole file, hex (local paths and ``pyarrow.fs`` URIs, or a path
    inside ``filesystem``)."""
    value = 0
    with open_input_file(path, filesystem) as f:
        while block := f.read(chunk):
            value = crc32c.crc32c(block, value)
    return f"{value:08x}"


@dataclass(frozen=True, slots=True)
class ShardEntry:
    stage: str
    shard: str
    input: InputIdentity
    input_crc32c: str
    config_hash: str
    code_version: str
    outputs: dict[str, int]  # relative output path (file or folder) -> rows
    records: int
    bad_records: int
    windows: int
    duration_s: float
    # relative path of every output file -> [bytes, CRC32C hex]; empty in older entries
    files: dict[str, list[int | str]] = field(default_factory=dict)

    def to_json(self) -> bytes:
        return json.dumps(asdict(self), indent=1, sort_keys=True).encode()

    @classmethod
    def from_json(cls, data: bytes, where: str | Path) -> ShardEntry:
        try:
            raw: dict[str, Any] = json.loads(data)
            raw["input"] = InputIdentity(**raw["input"])
            return cls(**raw)
        except (ValueError, TypeError, KeyError) as err:
            raise InputError(
                f"{where}: manifest entry is corrupt ({err}); delete it to redo its shard"
            ) from err


def _checksum(output: Output, relative: str) -> str:
    return file_checksum(output.path(relative), output.fs)


def stamp(out: OutputLike, outputs: dict[str, int]) -> dict[str, list[int | str]]:
    """Size and CRC32C of every file of ``outputs`` (folders: the files in them)."""
    output = Output.of(out)
    stamps: dict[str, list[int | str]] = {}
    for relative in outputs:
        size = output.size(relative)
        for name in [relative] if size is not None else output.files(relative):
            stamps[name] = [output.size(name) or 0, _checksum(output, name)]
    return stamps


def damage(out: OutputLike, entry: ShardEntry, *, checksums: bool) -> str | None:
    """What is wrong with ``entry``'s outputs as stored, in words, or None when they are as
    recorded: a file missing or of another size (always checked: one ``stat`` per file,
    or one request in a store), or of another CRC32C (with ``checksums``; reads every
    byte)."""
    output = Output.of(out)
    if not entry.files:  # an entry of an older version: the outputs must at least exist
        missing = [r for r in entry.outputs if not _exists(output, r)]
        return f"{missing[0]} is missing" if missing else None
    for relative, (size, crc) in entry.files.items():
        actual = output.size(relative)
        if actual is None:
            return f"{relative} is missing"
        if actual != size:
            return f"{relative} has {actual} B, the manifest says {size} B"
        if checksums and _checksum(output, relative) != crc:
            return f"{relative} has another checksum than the manifest records"
    return None


def _exists(output: Output, relative: str) -> bool:
    return output.size(relative) is not None or bool(output.files(relative))


def entry_path(stage: str, shard: str) -> str:
    return f"{MANIFEST_DIR}/{stage}/{shard}.json"


def read_entry(out: OutputLike, stage: str, shard: str) -> ShardEntry | None:
    """One shard's entry, None when it has none (not done, or being redone)."""
    output = Output.of(out)
    relative = entry_path(stage, shard)
    data = output.read_bytes(relative)
    return None if data is None else ShardEntry.from_json(data, output.uri(relative))


def read_entries(out: OutputLike, stage: str) -> dict[str, ShardEntry]:
    output = Output.of(out)
    entries = {}
    for relative in output.files(f"{MANIFEST_DIR}/{stage}"):
        name = relative.rsplit("/", 1)[-1]
        if name.endswith(".json") and not name.startswith(".") and relative.count("/") == 2:
            data = output.read_bytes(relative)
            if data is not None:  # gone since the listing: being redone
                entries[name.removesuffix(".json")] = ShardEntry.from_json(
                    data, output.uri(relative)
                )
    return entries


def write_entry(out: OutputLike, entry: ShardEntry, lease: str | None) -> None:
    """Commits a shard: its entry, written only while the job still holds ``lease``."""
    output = Output.of(out)
    check_lease(output, lease)
    output.write_bytes(entry_path(entry.stage, entry.shard), entry.to_json())


def forget_entry(out: OutputLike, stage: str, shard: str) -> None:
    Output.of(out).delete(entry_path(stage, shard))


def committed_outputs(out: OutputLike, stage: str, split: str | None = None) -> list[str]:
    """The Parquet files of ``stage`` that committed shards list, relative to ``out``,
    sorted; only these are the table in an object store, where a killed attempt's files
    may lie beside them until the next run."""
    infix = None if split is None else f"/{SPLIT_COLUMN}={split}/"
    return sorted(
        relative
        for entry in read_entries(out, stage).values()
        for relative in entry.outputs
        if relative.endswith(".parquet") and (infix is None or infix in relative)
    )


def committed_files(out: OutputLike, stage: str, split: str | None = None) -> list[str]:
    """:func:`committed_outputs` as names other tools open (local paths, ``s3://...``)."""
    output = Output.of(out)
    return [output.uri(relative) for relative in committed_outputs(output, stage, split)]


def collect_garbage(out: OutputLike, tables: list[str]) -> int:
    """In an object store: deletes the files under ``tables`` that no manifest entry lists,
    left by attempts that never committed (a killed worker, a shard being redone); returns
    how many. Call it holding the output's lock. On a local folder such files are
    temporaries, which ``io/atomic.remove_temporaries`` removes."""
    output = Output.of(out)
    if output.renames:
        return 0
    listed = {
        name
        for stage in tables
        for entry in read_entries(output, stage).values()
        for name in entry.outputs  # a table's outputs are files
    }
    removed = 0
    for table in tables:
        for relative in output.files(table):
            if relative not in listed:
                output.delete(relative)
                removed += 1
    return removed


CODE_VERSION = f"womd_tools {__version__}"
