"""One job per output folder: an exclusive lock file, taken over only from a dead owner.

The lock holds a random token, the job's lease: a worker commits a shard (writes its
manifest entry) only while the lock still holds its job's token (:func:`check_lease`), so a
worker that outlived its job never commits into a job that took the folder over since.
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
from pathlib import Path
from types import TracebackType

from womd_tools.errors import InputError
from womd_tools.io.atomic import temporary_name

LOCK_NAME = "_lock"


# Folders no job should write into: the root, the system's own, the user's home itself.
_SYSTEM_FOLDERS = frozenset(
    [
        "bin",
        "boot",
        "dev",
        "etc",
        "lib",
        "lib32",
        "lib64",
        "proc",
        "run",
        "sbin",
        "sys",
        "usr",
        "var",
    ]
)


def check_output_folder(out: Path) -> None:
    """Refuses system folders and the home folder as ``out=``, then checks it is writable
    (with a probe named like a temporary: concurrent jobs never share it)."""
    where = out.resolve()
    system = where == Path(where.anchor) or (
        where.parent == Path(where.anchor) and where.name in _SYSTEM_FOLDERS
    )
    if system or where.parts[1:2] in (("proc",), ("sys",), ("dev",)) or where == Path.home():
        raise InputError(f"out={out}: refusing to write into {where}; give a folder of its own")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = temporary_name(out / "write-probe")
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as err:
        raise InputError(f"out={out}: cannot write there ({err.strerror or err})") from err


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputLock:
    """``with OutputLock(out): ...`` holds ``<out>/_lock`` for the duration; taking it
    checks the folder first (:func:`check_output_folder`), for every kind of job."""

    def __init__(self, out: Path) -> None:
        self.path = out / LOCK_NAME
        self._held = False
        self.lease = uuid.uuid4().hex

    def __enter__(self) -> OutputLock:
        check_output_folder(self.path.parent)
        owner = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": time.time(),
            "lease": self.lease,
        }
        for _ in range(2):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if not self._stale():
                    raise self._locked_error() from None
                self.path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(owner, f)
            self._held = True
            return self
        raise self._locked_error()

    def _holder(self) -> dict[str, object]:
        return _read_holder(self.path)

    def _stale(self) -> bool:
        holder = self._holder()
        pid = holder.get("pid")
        same_host = holder.get("host") == socket.gethostname()
        return same_host and isinstance(pid, int) and not _alive(pid)

    def _locked_error(self) -> InputError:
        holder = self._holder()
        return InputError(
            f"{self.path.parent}: another job holds the output (pid {holder.get('pid', '?')} "
            f"on {holder.get('host', '?')}); if none is running, delete {self.path}"
        )

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._held:
            self.path.unlink(missing_ok=True)
            self._held = False


def _read_holder(path: Path) -> dict[str, object]:
    try:
        holder: dict[str, object] = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return holder


class LeaseLost(RuntimeError):
    """The job this worker works for no longer holds the output folder."""


def check_lease(out: Path, lease: str | None) -> None:
    """Raises :class:`LeaseLost` unless ``out``'s lock still holds ``lease`` (``None``: no
    lease to check, a caller outside a job)."""
    if lease is not None and _read_holder(out / LOCK_NAME).get("lease") != lease:
        raise LeaseLost(f"{out}: the job's lock is gone or another job's; not committing")
