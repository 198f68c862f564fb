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
from womd_tools.io.output import Output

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
        try:
            probe.write_bytes(b"")
        finally:  # a signal here (Ctrl-C as a job starts) must not leave the probe behind
            probe.unlink(missing_ok=True)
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
    checks a local folder first (:func:`check_output_folder`), for every kind of job.

    On this machine's filesystem the lock is an exclusive create. An object store has no
    exclusive create through ``pyarrow.fs``: there the lock is written, then read back,
    and a job that reads another's token gives up. Two jobs started within the same
    moment could both read their own; each commit then checks the lease
    (:func:`check_lease`), so at most the first shard of the slower one is wasted, and its
    files, never committed, are collected by the next run."""

    def __init__(self, out: Path | Output) -> None:
        self.output = Output.of(out)
        self._held = False
        self.lease = uuid.uuid4().hex

    def __enter__(self) -> OutputLock:
        owner = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "since": time.time(),
            "lease": self.lease,
        }
        if self.output.local is None:
            return self._take_in_store(json.dumps(owner).encode())
        check_output_folder(self.output.local)
        path = self.output.local / LOCK_NAME
        for _ in range(2):
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                if not self._stale():
                    raise self._locked_error() from None
                path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(owner, f)
            self._held = True
            return self
        raise self._locked_error()

    def _take_in_store(self, owner: bytes) -> OutputLock:
        if _read_holder(self.output) and not self._stale():
            raise self._locked_error()
        try:
            self.output.write_bytes(LOCK_NAME, owner)
        except OSError as err:
            raise InputError(f"out={self.output}: cannot write there ({err})") from err
        if _read_holder(self.output).get("lease") != self.lease:
            raise self._locked_error()
        self._held = True
        return self

    def _stale(self) -> bool:
        holder = _read_holder(self.output)
        pid = holder.get("pid")
        same_host = holder.get("host") == socket.gethostname()
        return same_host and isinstance(pid, int) and not _alive(pid)

    def _locked_error(self) -> InputError:
        holder = _read_holder(self.output)
        return InputError(
            f"{self.output}: another job holds the output (pid {holder.get('pid', '?')} "
            f"on {holder.get('host', '?')}); if none is running, delete "
            f"{self.output.uri(LOCK_NAME)}"
        )

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._held:
            if _read_holder(self.output).get("lease") == self.lease:
                self.output.delete(LOCK_NAME)
            self._held = False


def _read_holder(output: Output) -> dict[str, object]:
    try:
        data = output.read_bytes(LOCK_NAME)
        holder: dict[str, object] = json.loads(data) if data is not None else {}
    except (OSError, ValueError):
        return {}
    return holder


class LeaseLost(RuntimeError):
    """The job this worker works for no longer holds the output folder."""


def check_lease(out: Path | Output, lease: str | None) -> None:
    """Raises :class:`LeaseLost` unless ``out``'s lock still holds ``lease`` (``None``: no
    lease to check, a caller outside a job)."""
    if lease is not None and _read_holder(Output.of(out)).get("lease") != lease:
        raise LeaseLost(f"{out}: the job's lock is gone or another job's; not committing")
