"""Exception types. Every error about input data names where it happened.

A caller that processes many records catches :class:`RecordError` per record (to quarantine
it) and lets everything else (:class:`InputError` for whole files, bugs) propagate.
"""

from __future__ import annotations


class WomdError(Exception):
    """Base class of every error this project raises on purpose."""


class InputError(WomdError):
    """A whole input is unusable: missing, unreadable, not a file of the expected kind."""


class ConfigError(WomdError):
    """An override or setting is invalid; raised before any work starts."""


class MissingDependencyError(WomdError, ImportError):
    """An optional package is needed and not installed; the message says how to install it."""


class RecordError(WomdError):
    """A problem with one record of one file.

    Attributes:
        path: the file (local path or URI) the record came from.
        record_index: 0-based index of the record in the file.
        offset: byte offset of the record's header in the (decompressed) stream.
        problem: what is wrong, in words.
    """

    def __init__(self, path: str, record_index: int, offset: int, problem: str) -> None:
        self.path = path
        self.record_index = record_index
        self.offset = offset
        self.problem = problem
        super().__init__(f"{path}: record {record_index} at byte {offset}: {problem}")

    def __reduce__(self) -> tuple[type[RecordError], tuple[str, int, int, str]]:
        # Keeps the error intact across process boundaries (process pools, Ray).
        return (type(self), (self.path, self.record_index, self.offset, self.problem))


class FramingError(RecordError):
    """The TFRecord framing is broken."""


class TruncatedRecordError(FramingError):
    """The file ends inside a record header, payload or footer."""


class CompressionError(FramingError):
    """A GZIP file's stream is corrupt or ends early: nothing after this record can be read."""


class RecordTooLargeError(FramingError):
    """A length field is larger than the configured bound (often a corrupted length)."""


class LengthCrcError(FramingError):
    """The masked CRC32C of the length field does not match."""


class DataCrcError(FramingError):
    """The masked CRC32C of the payload does not match."""


class DecodeError(RecordError):
    """The payload is not a valid protobuf message of the expected type."""


class ValidationError(RecordError):
    """The message parsed, but its content breaks an invariant (shapes, indices, values)."""
