"""Where a record came from: the file, the record index and the byte offset that every error
message names."""

from __future__ import annotations

from dataclasses import dataclass

from womd_tools.errors import DecodeError, ValidationError


@dataclass(frozen=True, slots=True)
class Source:
    """Where a record came from, for error messages and provenance."""

    path: str = "<bytes>"
    record_index: int = 0
    offset: int = 0

    def error(self, kind: type[DecodeError | ValidationError], problem: str) -> Exception:
        return kind(self.path, self.record_index, self.offset, problem)
