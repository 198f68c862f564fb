"""Deterministic fault points for fault-injection tests.

``WOMD_PREP_CRASH=<point>:<n>`` makes the process kill itself with SIGKILL the ``n``-th time
(1-based, counted per process) it passes :func:`checkpoint` ``(point)``;
``WOMD_PREP_OSERROR=<point>:<n>:<ERRNO>`` (e.g. ``before_rename:2:ENOSPC``) raises that
``OSError`` there instead, as a full disk or a read-only filesystem would. Unset, a
checkpoint costs two dictionary lookups.
"""

from __future__ import annotations

import errno
import os
import signal
from pathlib import Path

_counts: dict[str, int] = {}


def checkpoint(point: str) -> None:
    crash, oserror = os.environ.get("WOMD_PREP_CRASH"), os.environ.get("WOMD_PREP_OSERROR")
    if not crash and not oserror:
        return
    _counts[point] = _counts.get(point, 0) + 1
    if crash:
        name, _, nth = crash.partition(":")
        if name == point and _counts[point] == int(nth or 1):
            os.kill(os.getpid(), signal.SIGKILL)
    if oserror:
        name, nth, code = ([*oserror.split(":"), "", ""])[:3]
        if name == point and _counts[point] == int(nth or 1):
            number = getattr(errno, code or "ENOSPC")
            raise OSError(number, f"{os.strerror(number)} (injected at {point})")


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
