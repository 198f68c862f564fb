"""Input shards for job tests, made from the real sample record with distinct scenario ids."""

from __future__ import annotations

from pathlib import Path

from womd_tools.io import TFRecordWriter
from womd_tools.scenario.protos import scenario_pb2


def write_shards(
    folder: Path, scenario_bytes: bytes, num_shards: int, per_shard: int, corrupt: int = 0
) -> list[Path]:
    """``num_shards`` files of ``per_shard`` scenarios; the first ``corrupt`` records of
    shard 0 are replaced by bytes that are not a Scenario."""
    message = scenario_pb2().Scenario.FromString(scenario_bytes)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for shard in range(num_shards):
        path = folder / f"training.tfrecord-{shard:05d}-of-{num_shards:05d}"
        with TFRecordWriter(path) as writer:
            for i in range(per_shard):
                if shard == 0 and i < corrupt:
                    writer.write(b"\x08\x01not a scenario")
                    continue
                message.scenario_id = f"{shard:03d}{i:03d}synthetic-id"
                writer.write(message.SerializeToString())
        paths.append(path)
    return paths


def table_hashes(
    out: Path, tables: tuple[str, ...] = ("windows", "maps"), *, ignore_source: bool = False
) -> tuple[str, ...]:
    """Content hashes of an output's tables, keyed by window; with ``ignore_source``,
    without the input path the windows name (runs on copied inputs)."""
    from womd_tools.tables.content import content_hash, read_table

    read = [read_table(out, t) for t in tables]
    if ignore_source:
        read = [t.drop_columns([c for c in ("source_path",) if c in t.column_names]) for t in read]
    return tuple(content_hash(t, ["scenario_id", "window_index"]) for t in read)


def cache_arrays(out: Path) -> dict[str, tuple[tuple[int, ...], str, bytes]]:
    """Every cache array of an output: shape, dtype and bytes, by path under ``out``."""
    import numpy as np

    arrays = {}
    for path in sorted((out / "cache").rglob("*.npy")):
        array = np.load(path, allow_pickle=False)
        arrays[path.relative_to(out).as_posix()] = (array.shape, array.dtype.str, array.tobytes())
    return arrays


def prep_contents(
    out: Path,
) -> tuple[tuple[str, ...], dict[str, tuple[tuple[int, ...], str, bytes]]]:
    """What a windows + maps + cache job made: its tables' content hashes and every cache
    array; two runs that must agree compare these."""
    return table_hashes(out), cache_arrays(out)


def temporaries(out: Path) -> list[Path]:
    """This project's temporaries anywhere under ``out`` (womd_tools.io.atomic names)."""
    from womd_tools.io.atomic import is_temporary

    return [p for p in out.rglob(".*") if is_temporary(p.name)]


def process_group_gone(pgid: int, timeout: float = 5.0) -> bool:
    """Whether every process of group ``pgid`` (a job and its workers) ends within
    ``timeout`` seconds."""
    import os
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False
