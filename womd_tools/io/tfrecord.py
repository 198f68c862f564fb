"""TFRecord framing: strict reader, writer and record index.

A TFRecord file is a sequence of records, each framed as::

    uint64 length          (little endian)
    uint32 masked_crc32c(length bytes)
    byte   data[length]
    uint32 masked_crc32c(data)

Both CRCs are verified by default. A length above ``max_record_bytes`` is refused before
anything is allocated, so a corrupted length field never asks for gigabytes. GZIP files are
recognised by their magic bytes. Every error names the file, the record index, the byte
offset (in the decompressed stream) and the problem.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import TracebackType

import crc32c
import numpy as np
import pyarrow as pa
import pyarrow.fs as pafs

from womd_tools.errors import (
    CompressionError,
    DataCrcError,
    FramingError,
    InputError,
    LengthCrcError,
    RecordTooLargeError,
    TruncatedRecordError,
)
from womd_tools.io.fs import PathLike, open_input_file, open_output_stream

DEFAULT_MAX_RECORD_BYTES = 64 * 1024 * 1024
_HEADER = struct.Struct("<QI")
_FOOTER = struct.Struct("<I")
_GZIP_MAGIC = b"\x1f\x8b"
_MASK_DELTA = 0xA282EAD8


def masked_crc32c(data: bytes | memoryview) -> int:
    """The CRC32C of ``data``, rotated and offset as TFRecord framing stores it."""
    crc = crc32c.crc32c(data)
    return (((crc >> 15) | (crc << 17)) + _MASK_DELTA) & 0xFFFFFFFF


@dataclass(frozen=True, slots=True)
class Record:
    """One record's payload and where it was found."""

    index: int
    offset: int
    data: bytes


@dataclass(frozen=True, slots=True)
class RecordIndex:
    """Offsets of the records of one file, for random access.

    Attributes:
        path: the file the index describes.
        offsets: ``(num_records,)`` int64 byte offset of each record header.
        lengths: ``(num_records,)`` int64 payload length of each record.
        compressed: whether the offsets are into a decompressed GZIP stream.
    """

    path: str
    offsets: np.ndarray
    lengths: np.ndarray
    compressed: bool

    def __len__(self) -> int:
        return int(self.offsets.shape[0])


class TFRecordReader:
    """Reads the records of one TFRecord file (plain or GZIP), checking framing and CRCs.

    Args:
        path: local path or ``pyarrow.fs`` URI.
        filesystem: optional ``pyarrow.fs`` filesystem that ``path`` lives in.
        max_record_bytes: refuse records whose length field is larger than this.
        verify_crc: check both masked CRC32Cs (the default; turn off only to salvage data).
    """

    def __init__(
        self,
        path: PathLike,
        *,
        filesystem: pafs.FileSystem | None = None,
        max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
        verify_crc: bool = True,
    ) -> None:
        if max_record_bytes <= 0:
            raise ValueError(f"max_record_bytes must be positive, got {max_record_bytes}")
        self.path = str(path)
        self._filesystem = filesystem
        self.max_record_bytes = max_record_bytes
        self.verify_crc = verify_crc
        with open_input_file(path, filesystem) as probe:
            self.compressed = probe.read(2) == _GZIP_MAGIC

    def _open(self) -> pa.NativeFile:
        raw = open_input_file(self.path, self._filesystem)
        if self.compressed:
            return pa.CompressedInputStream(raw, "gzip")
        return raw

    def __iter__(self) -> Iterator[Record]:
        """Yields every record in order; raises a :class:`FramingError` at the first bad one."""
        for item in self._records(stop_on_data_crc=True):
            assert isinstance(item, Record)
            yield item

    def _records(self, *, stop_on_data_crc: bool) -> Iterator[Record | DataCrcError]:
        with self._open() as stream:
            offset = 0
            index = 0
            while True:
                with self._decompression_errors(index, offset):
                    length = self._read_header(stream, index, offset)
                    if length is None:
                        return
                    try:
                        record: Record | DataCrcError = Record(
                            index, offset, self._read_payload(stream, index, offset, length)
                        )
                    except DataCrcError as err:
                        if stop_on_data_crc:
                            raise
                        record = err
                yield record
                offset += _HEADER.size + length + _FOOTER.size
                index += 1

    @contextmanager
    def _decompression_errors(self, index: int, offset: int) -> Iterator[None]:
        """A broken GZIP stream (pyarrow raises ``OSError``) as a framing error of the
        record being read, so that it is quarantined like any broken framing."""
        try:
            yield
        except OSError as err:
            if not self.compressed:
                raise
            raise CompressionError(
                self.path, index, offset, f"GZIP stream is corrupt or truncated ({err})"
            ) from err

    def scan(self) -> Iterator[Record | FramingError]:
        """Like iteration, but reports bad records instead of raising.

        A payload CRC mismatch leaves the framing intact, so the scan yields the error and
        goes on with the next record; any other framing error ends the file (nothing after
        a broken length can be trusted) and is yielded last.
        """
        records = iter(self._records(stop_on_data_crc=False))
        while True:
            try:
                item = next(records)
            except StopIteration:
                return
            except FramingError as err:
                yield err
                return
            yield item

    def build_index(self) -> RecordIndex:
        """Scans the headers (and length CRCs) only, skipping payloads where it can seek."""
        offsets: list[int] = []
        lengths: list[int] = []
        with self._open() as stream:
            offset = 0
            while True:
                with self._decompression_errors(len(offsets), offset):
                    length = self._read_header(stream, len(offsets), offset)
                    if length is None:
                        break
                    skip = length + _FOOTER.size
                    if self.compressed:  # GZIP streams cannot seek
                        got = skip if _read_exactly_or_none(stream, skip) is not None else 0
                    else:
                        got = min(skip, stream.size() - stream.tell())
                        stream.seek(stream.tell() + got)
                offsets.append(offset)
                lengths.append(length)
                if got < skip:
                    raise TruncatedRecordError(
                        self.path, len(offsets) - 1, offset, "file ends inside the payload"
                    )
                offset += _HEADER.size + skip
        return RecordIndex(
            path=self.path,
            offsets=np.asarray(offsets, dtype=np.int64),
            lengths=np.asarray(lengths, dtype=np.int64),
            compressed=self.compressed,
        )

    def read(self, index: RecordIndex, record_index: int) -> Record:
        """Reads one record by its position in ``index`` (seeks in plain files)."""
        if not 0 <= record_index < len(index):
            raise IndexError(f"{self.path}: record {record_index} of {len(index)} requested")
        offset = int(index.offsets[record_index])
        if self.compressed:
            for record in self:
                if record.index == record_index:
                    return record
            raise TruncatedRecordError(self.path, record_index, offset, "record vanished")
        with self._open() as stream:
            stream.seek(offset)
            length = self._read_header(stream, record_index, offset)
            if length is None:
                raise TruncatedRecordError(self.path, record_index, offset, "no record here")
            data = self._read_payload(stream, record_index, offset, length)
        return Record(index=record_index, offset=offset, data=data)

    def _read_header(self, stream: pa.NativeFile, index: int, offset: int) -> int | None:
        header = stream.read(_HEADER.size)
        if not header:
            return None
        if len(header) < _HEADER.size:
            raise TruncatedRecordError(
                self.path, index, offset, f"file ends inside the 12-byte header ({len(header)} B)"
            )
        length, length_crc = _HEADER.unpack(header)
        if self.verify_crc and masked_crc32c(header[:8]) != length_crc:
            hint = " (is this a TFRecord file?)" if index == 0 else ""
            raise LengthCrcError(
                self.path, index, offset, f"length field CRC mismatch, length reads {length}{hint}"
            )
        if length > self.max_record_bytes:
            raise RecordTooLargeError(
                self.path,
                index,
                offset,
                f"length field says {length} B, above the bound of {self.max_record_bytes} B",
            )
        return int(length)

    def _read_payload(self, stream: pa.NativeFile, index: int, offset: int, length: int) -> bytes:
        body = _read_exactly_or_none(stream, length + _FOOTER.size)
        if body is None:
            raise TruncatedRecordError(
                self.path, index, offset, f"file ends inside the {length} B payload or its CRC"
            )
        data = body[:length]
        if self.verify_crc:
            (data_crc,) = _FOOTER.unpack_from(body, length)
            if masked_crc32c(data) != data_crc:
                raise DataCrcError(self.path, index, offset, f"payload CRC mismatch ({length} B)")
        return data


def _read_exactly_or_none(stream: pa.NativeFile, size: int) -> bytes | None:
    data = stream.read(size)
    if len(data) == size:
        return bytes(data)
    # Compressed streams may return short reads before the end.
    parts = [data]
    remaining = size - len(data)
    while remaining > 0:
        more = stream.read(remaining)
        if not more:
            return None
        parts.append(more)
        remaining -= len(more)
    return b"".join(parts)


class TFRecordWriter:
    """Writes framed records to a local path or URI, optionally GZIP-compressed.

    Use as a context manager; the file is complete only after :meth:`close`.
    """

    def __init__(
        self,
        path: PathLike,
        *,
        filesystem: pafs.FileSystem | None = None,
        gzip: bool = False,
    ) -> None:
        self.path = str(path)
        try:
            raw = open_output_stream(path, filesystem)
        except OSError as err:
            raise InputError(f"{self.path}: cannot open for writing: {err}") from err
        self._stream = pa.CompressedOutputStream(raw, "gzip") if gzip else raw
        self.num_records = 0

    def write(self, data: bytes) -> None:
        """Appends one record."""
        length = struct.pack("<Q", len(data))
        self._stream.write(length + struct.pack("<I", masked_crc32c(length)))
        self._stream.write(data)
        self._stream.write(_FOOTER.pack(masked_crc32c(data)))
        self.num_records += 1

    def close(self) -> None:
        self._stream.close()

    def __enter__(self) -> TFRecordWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
