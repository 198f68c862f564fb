"""``womd-prep explore out=DIR|URI [window=SCENARIO_ID[:INDEX]] [split=NAME]
[max_windows=50] [html=FILE]``: the explorer page of a prepared output (``explore.py``),
written to ``html=`` (default ``<out>/explore.html``)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from womd_tools.cli.settings import key_values, window_key
from womd_tools.errors import ConfigError
from womd_tools.io.output import Output

KEYS = ("out", "window", "split", "max_windows", "html")


def main(argv: Sequence[str]) -> int:
    from womd_tools.explore import explorer_page

    args = key_values("explore", argv, KEYS)
    window = window_key(args["window"]) if "window" in args else None
    limit = args.get("max_windows", "50")
    if not limit.isdigit() or int(limit) < 1:
        raise ConfigError(f"max_windows={limit}: a whole number of at least 1")
    output = Output.of(args["out"])
    page = explorer_page(output, split=args.get("split"), window=window, max_windows=int(limit))
    if "html" in args:
        target = Path(args["html"])
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(page)
        where = str(target)
    else:
        output.write_bytes("explore.html", page.encode())
        where = output.uri("explore.html")
    print(f"explore: {where}")
    return 0
