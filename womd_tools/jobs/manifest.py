"""The manifest: one JSON entry per completed shard, written last and atomically.

A shard is done exactly when its entry exists, matches the input's identity and the job's
config hash, and its output files are as the entry recorded them (size always; CRC32C with
``verify=true``, see :func:`damage`); anything else (no entry, a changed input, a missing
or damaged output) means it is redone.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import crc32c

from womd_tools import __version__
from womd_tools.errors import InputError
from womd_tools.io.atomic import write_bytes_atomically
from womd_tools.io.fs import file_identity, open_input_file
from womd_tools.jobs.lock import check_lease

MANIFEST_DIR = "_manifest"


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


def file_checksum(path: str, chunk: int = 8 << 20) -> str:
    """CRC32C of the whole file, hex (local paths and ``pyarrow.fs`` URIs)."""
    value = 0
    with open_input_file(path) as f:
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
    def from_json(cls, data: bytes, where: Path) -> ShardEntry:
        try:
            raw: dict[str, Any] = json.loads(data)
            raw["input"] = InputIdentity(**raw["input"])
            return cls(**raw)
        except (ValueError, TypeError, KeyError) as err:
            raise InputError(
                f"{where}: manifest entry is corrupt ({err}); delete it to redo its shard"
            ) from err


def stamp(out: Path, outputs: dict[str, int]) -> dict[str, list[int | str]]:
    """Size and CRC32C of every file of ``outputs`` (folders: the files in them)."""
    stamps: dict[str, list[int | str]] = {}
    for relative in outputs:
        path = out / relative
        for file in sorted(path.rglob("*")) if path.is_dir() else [path]:
            if file.is_file():
                name = file.relative_to(out).as_posix()
                stamps[name] = [file.stat().st_size, file_checksum(str(file))]
    return stamps


def damage(out: Path, entry: ShardEntry, *, checksums: bool) -> str | None:
    """What is wrong with ``entry``'s outputs on disk, in words, or None when they are as
    recorded: a file missing or of another size (always checked: one ``stat`` per file),
    or of another CRC32C (with ``checksums``; reads every byte)."""
    if not entry.files:  # an entry of an older version: the outputs must at least exist
        missing = [r for r in entry.outputs if not (out / r).exists()]
        return f"{missing[0]} is missing" if missing else None
    for relative, (size, crc) in entry.files.items():
        path = out / relative
        if not path.is_file():
            return f"{relative} is missing"
        if path.stat().st_size != size:
            return f"{relative} has {path.stat().st_size} B, the manifest says {size} B"
        if checksums and file_checksum(str(path)) != crc:
            return f"{relative} has another checksum than the manifest records"
    return None


def entry_path(out: Path, stage: str, shard: str) -> Path:
    return out / MANIFEST_DIR / stage / f"{shard}.json"


def read_entry(out: Path, stage: str, shard: str) -> ShardEntry | None:
    """One shard's entry, None when it has none (not done, or being redone)."""
    path = entry_path(out, stage, shard)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    return ShardEntry.from_json(data, path)


def read_entries(out: Path, stage: str) -> dict[str, ShardEntry]:
    folder = out / MANIFEST_DIR / stage
    if not folder.is_dir():
        return {}
    return {
        p.stem: ShardEntry.from_json(p.read_bytes(), p)
        for p in sorted(folder.glob("*.json"))
        if not p.name.startswith(".")
    }


def write_entry(out: Path, entry: ShardEntry, lease: str | None) -> None:
    """Commits a shard: its entry, written only while the job still holds ``lease``."""
    check_lease(out, lease)
    write_bytes_atomically(entry_path(out, entry.stage, entry.shard), entry.to_json())


def forget_entry(out: Path, stage: str, shard: str) -> None:
    entry_path(out, stage, shard).unlink(missing_ok=True)


CODE_VERSION = f"womd_tools {__version__}"
