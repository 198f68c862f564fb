"""Which files a command reads: one rule for every verb that takes TFRecord inputs
(``inspect PATH...``, ``render input=``, the stage jobs' ``input=``)."""

from __future__ import annotations

import glob
import os
import sys
from pathlib import Path

from womd_tools.errors import InputError
from womd_tools.io.fs import file_identity, is_glob_candidate, is_tfrecord_name, list_tfrecords


def expand_inputs(specs: tuple[str, ...]) -> list[str]:
    """Files named by paths, folders (their TFRecord shards) and globs (regular files, not
    hidden, not sidecars), sorted; the same local file under two names (a symlink, a
    repeated spec) is read once, with a warning."""
    files: list[str] = []
    for spec in specs:
        path = Path(spec)
        if "://" in spec:  # a pyarrow.fs URI: gs://, s3://, file://, ...
            matched = list_tfrecords(spec)
        elif path.is_dir():
            matched = sorted(
                str(p) for p in path.iterdir() if is_tfrecord_name(p.name) and p.is_file()
            )
        elif any(c in spec for c in "*?["):
            globbed = glob.glob(spec)  # noqa: PTH207 (absolute patterns too)
            matched = sorted(
                f for f in globbed if Path(f).is_file() and is_glob_candidate(Path(f).name)
            )
        else:
            matched = [spec] if path.exists() else []
        if not matched:
            raise InputError(f"input {spec}: no such file, or it matches no TFRecord files")
        files += matched
    empty = [f for f in files if file_identity(f)[0] == 0]
    if empty:
        raise InputError(f"input {empty[0]} is empty (0 bytes)")
    unique: dict[str, str] = {}  # the file itself -> the name it is read under
    for name in sorted(dict.fromkeys(f if "://" in f else str(Path(f)) for f in files)):
        real = name if "://" in name else os.path.realpath(name)
        if real in unique:
            print(
                f"womd-prep: warning: input {name} is the same file as {unique[real]}; read once",
                file=sys.stderr,
            )
            continue
        unique[real] = name
    return sorted(unique.values())
