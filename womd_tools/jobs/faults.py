"""Deterministic crash points for fault-injection tests.

``WOMD_PREP_CRASH=<point>:<n>`` makes the process kill itself with SIGKILL the ``n``-th time
(1-based, counted per process) it passes :func:`checkpoint` ``(point)``. Unset, a checkpoint
costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal
from pathlib import Path

_counts: dict[str, int] = {}


def checkpoint(point: str) -> None:
    spec = os.environ.get("WOMD_PREP_CRASH")
    if not spec:
        return
    name, _, nth = spec.partition(":")
    if name != point:
        return
    _counts[point] = _counts.get(point, 0) + 1
    if _counts[point] == int(nth or 1):
        os.kill(os.getpid(), signal.SIGKILL)


class InjectedFailure(RuntimeError):
    """Raised by :func:`fail_once` to exercise task retries."""


def fail_once(tag: str) -> None:
    """With ``WOMD_PREP_FAIL_ONCE=<dir>``, the first task to pass here with ``tag`` raises
    (leaving ``<dir>/<tag>`` behind); every later pass, in any process, goes on."""
    folder = os.environ.get("WOMD_PREP_FAIL_ONCE")
    if not folder:
        return
    try:
        with (Path(folder) / tag.replace("/", "_")).open("x"):
            pass
    except FileExistsError:
        return
    raise InjectedFailure(f"injected failure of task {tag} (WOMD_PREP_FAIL_ONCE)")
