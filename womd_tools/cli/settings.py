"""``key=value`` arguments of the small verbs that take a fixed set of keys (``files``,
``explore``), checked in one place: an unknown key or a bare word is a usage error; and the
``window=`` key of ``render`` and ``explore``."""

from __future__ import annotations

from collections.abc import Sequence

from womd_tools.errors import ConfigError


def key_values(
    verb: str, argv: Sequence[str], keys: Sequence[str], *, required: Sequence[str] = ("out",)
) -> dict[str, str]:
    args: dict[str, str] = {}
    for arg in argv:
        key, equals, value = arg.partition("=")
        if not equals or key not in keys:
            raise ConfigError(f"{verb}: {arg!r} is not one of {', '.join(k + '=' for k in keys)}")
        args[key] = value
    if missing := [k for k in required if k not in args]:
        raise ConfigError(f"{verb} needs {missing[0]}=")
    return args


def window_key(text: str) -> tuple[str, int]:
    """``window=SCENARIO_ID[:WINDOW_INDEX]`` (index 0 when left out)."""
    scenario_id, colon, index = text.partition(":")
    index = index if colon else "0"
    if not scenario_id or not index.isdigit():
        raise ConfigError(f"window={text}: expected SCENARIO_ID[:WINDOW_INDEX]")
    return scenario_id, int(index)
