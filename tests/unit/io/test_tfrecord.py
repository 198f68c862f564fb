from __future__ import annotations

import gzip
import struct
from pathlib import Path

import numpy as np
import pyarrow.fs as pafs
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from womd_tools.errors import (
    CompressionError,
    DataCrcError,
    InputError,
    LengthCrcError,
    RecordTooLargeError,
    TruncatedRecordError,
)
from womd_tools.io import TFRecordReader, TFRecordWriter, masked_crc32c


def write(path: Path, payloads: list[bytes], gzip: bool = False) -> Path:
    with TFRecordWriter(path, gzip=gzip) as writer:
        for payload in payloads:
            writer.write(payload)
    return path


@settings(max_examples=40, deadline=None)
@given(payloads=st.lists(st.binary(max_size=3000), max_size=8), compressed=st.booleans())
def test_round_trip_any_record_sizes(tmp_path_factory, payloads, compressed):
    path = write(tmp_path_factory.mktemp("rt") / "f.tfrecord", payloads, gzip=compressed)
    reader = TFRecordReader(path)
    assert reader.compressed == compressed
    assert [r.data for r in reader] == payloads
    index = reader.build_index()
    assert len(index) == len(payloads)
    for i in reversed(range(len(payloads))):
        assert reader.read(index, i).data == payloads[i]


def test_masked_crc_is_crc32c_rotated_and_offset():
    import crc32c

    assert crc32c.crc32c(b"123456789") == 0xE3069283  # the CRC-32C check value
    crc = 0xE3069283
    assert masked_crc32c(b"123456789") == (((crc >> 15) | (crc << 17)) + 0xA282EAD8) % 2**32


def test_real_sample_framing_verifies(scenario_path, example_path):
    for path in (scenario_path, example_path):
        (record,) = TFRecordReader(path)
        header = path.read_bytes()[:12]
        assert struct.unpack("<I", header[8:])[0] == masked_crc32c(header[:8])
        assert len(record.data) == struct.unpack("<Q", header[:8])[0]


def test_offsets_in_index_and_records_agree(tmp_path):
    path = write(tmp_path / "f.tfrecord", [b"a" * 5, b"", b"b" * 100])
    index = TFRecordReader(path).build_index()
    assert index.offsets.tolist() == [0, 21, 37]
    assert index.lengths.tolist() == [5, 0, 100]
    assert [r.offset for r in TFRecordReader(path)] == [0, 21, 37]


def test_empty_file_has_no_records(tmp_path):
    path = tmp_path / "empty.tfrecord"
    path.write_bytes(b"")
    assert list(TFRecordReader(path)) == []
    assert len(TFRecordReader(path).build_index()) == 0


@pytest.mark.parametrize("cut", [3, 12, 20, 40])
def test_truncated_file_names_record_and_offset(tmp_path, cut):
    path = write(tmp_path / "f.tfrecord", [b"x" * 10, b"y" * 30])  # records at 0 and 26
    data = path.read_bytes()
    path.write_bytes(data[: 26 + cut])
    with pytest.raises(TruncatedRecordError) as info:
        list(TFRecordReader(path))
    err = info.value
    assert (err.record_index, err.offset, err.path) == (1, 26, str(path))
    assert "record 1 at byte 26" in str(err)


def test_flipped_payload_byte_is_a_crc_error_naming_the_record(tmp_path):
    path = write(tmp_path / "f.tfrecord", [b"first", b"second", b"third"])
    data = bytearray(path.read_bytes())
    data[21 + 12 + 2] ^= 0x01  # inside the payload of record 1
    path.write_bytes(bytes(data))
    with pytest.raises(DataCrcError, match=r"record 1 at byte 21: payload CRC mismatch"):
        list(TFRecordReader(path))
    # A scan reports the bad record and still delivers the ones after it.
    scanned = list(TFRecordReader(path).scan())
    assert [type(x).__name__ for x in scanned] == ["Record", "DataCrcError", "Record"]
    assert scanned[2].data == b"third"


def test_flipped_length_byte_is_a_length_crc_error(tmp_path):
    path = write(tmp_path / "f.tfrecord", [b"first"])
    data = bytearray(path.read_bytes())
    data[0] ^= 0x04
    path.write_bytes(bytes(data))
    with pytest.raises(LengthCrcError, match="record 0 at byte 0"):
        list(TFRecordReader(path))


def test_huge_length_field_is_refused_before_allocating(tmp_path):
    length = struct.pack("<Q", 2**62)
    path = tmp_path / "huge.tfrecord"
    path.write_bytes(length + struct.pack("<I", masked_crc32c(length)) + b"tiny")
    with pytest.raises(RecordTooLargeError, match="above the bound"):
        list(TFRecordReader(path))
    with pytest.raises(RecordTooLargeError):
        TFRecordReader(path).build_index()


def test_record_length_bound_is_a_setting(tmp_path):
    path = write(tmp_path / "f.tfrecord", [b"z" * 1000])
    with pytest.raises(RecordTooLargeError, match="1000 B, above the bound of 999 B"):
        list(TFRecordReader(path, max_record_bytes=999))
    assert len(list(TFRecordReader(path, max_record_bytes=1000))) == 1


def test_not_a_tfrecord_file(tmp_path):
    path = tmp_path / "notes.txt"
    path.write_text("this is certainly not a TFRecord file\n" * 4)
    with pytest.raises(LengthCrcError, match=r"is this a TFRecord file\?"):
        list(TFRecordReader(path))


def test_missing_file_and_directory_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        TFRecordReader(tmp_path / "nope.tfrecord")
    with pytest.raises(InputError, match="not a regular file"):
        TFRecordReader(tmp_path)


def test_gzip_file_written_by_another_tool(tmp_path):
    plain = write(tmp_path / "plain.tfrecord", [b"one", b"two" * 50])
    packed = tmp_path / "packed.tfrecord.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes()))
    reader = TFRecordReader(packed)
    assert reader.compressed
    assert [r.data for r in reader] == [b"one", b"two" * 50]


def test_truncated_gzip_file(tmp_path):
    plain = write(tmp_path / "plain.tfrecord", [np.random.default_rng(0).bytes(5000)])
    packed = tmp_path / "packed.gz"
    packed.write_bytes(gzip.compress(plain.read_bytes())[:-2000])
    with pytest.raises((TruncatedRecordError, CompressionError), match=str(packed)):
        list(TFRecordReader(packed))
    scanned = list(TFRecordReader(packed).scan())  # what the stage jobs read: quarantined
    assert isinstance(scanned[-1], (TruncatedRecordError, CompressionError))


def test_corrupt_gzip_stream_is_a_framing_error_naming_the_file(tmp_path):
    plain = write(tmp_path / "plain.tfrecord", [np.random.default_rng(0).bytes(5000)] * 3)
    data = bytearray(gzip.compress(plain.read_bytes()))
    data[len(data) // 2] ^= 0xFF
    packed = tmp_path / "packed.gz"
    packed.write_bytes(bytes(data))
    (error,) = [item for item in TFRecordReader(packed).scan() if isinstance(item, Exception)]
    assert isinstance(error, CompressionError)
    assert str(packed) in str(error)
    with pytest.raises(CompressionError):
        TFRecordReader(packed).build_index()


def test_pyarrow_filesystem_path_and_uri(tmp_path):
    fs = pafs.SubTreeFileSystem(str(tmp_path), pafs.LocalFileSystem())
    write_path = "shards/a.tfrecord"
    with TFRecordWriter(write_path, filesystem=fs) as writer:
        writer.write(b"via a filesystem")
    assert (tmp_path / "shards" / "a.tfrecord").is_file()
    assert [r.data for r in TFRecordReader(write_path, filesystem=fs)] == [b"via a filesystem"]
    uri = (tmp_path / "shards" / "a.tfrecord").as_uri()  # file:// goes through from_uri
    assert [r.data for r in TFRecordReader(uri)] == [b"via a filesystem"]
