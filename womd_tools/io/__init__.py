"""Byte-level input and output: filesystems (local paths and ``pyarrow.fs`` URIs) and
TFRecord framing."""

from womd_tools.io.fs import open_input_file, open_output_stream, resolve
from womd_tools.io.tfrecord import (
    DEFAULT_MAX_RECORD_BYTES,
    Record,
    RecordIndex,
    TFRecordReader,
    TFRecordWriter,
    masked_crc32c,
)

__all__ = [
    "DEFAULT_MAX_RECORD_BYTES",
    "Record",
    "RecordIndex",
    "TFRecordReader",
    "TFRecordWriter",
    "masked_crc32c",
    "open_input_file",
    "open_output_stream",
    "resolve",
]
