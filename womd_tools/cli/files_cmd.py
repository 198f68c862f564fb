"""``womd-prep files out=DIR|URI [stage=windows] [split=NAME]``: the committed files of a
table, one per line, for the tools that take a list of files (DuckDB's ``read_parquet``,
polars' ``scan_parquet``, ``gsutil``/``aws s3 cp``). In a bucket these are the table; files
of attempts that never committed may lie beside them until the next run (``io/output.py``)."""

from __future__ import annotations

from collections.abc import Sequence

from womd_tools.cli.settings import key_values
from womd_tools.errors import InputError
from womd_tools.io.output import Output
from womd_tools.jobs.manifest import committed_files, read_entries

KEYS = ("out", "stage", "split")


def main(argv: Sequence[str]) -> int:
    args = {"stage": "windows"} | key_values("files", argv, KEYS)
    output = Output.of(args["out"])
    if not read_entries(output, args["stage"]):
        raise InputError(f"{output}: no finished {args['stage']} shards")
    for name in committed_files(output, args["stage"], args.get("split")):
        print(name)
    return 0
