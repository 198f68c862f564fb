"""Fast extraction of repeated fixed-layout sub-messages straight from protobuf wire bytes.

Reading ``state.center_x`` for every state of every track through the protobuf API costs
tens of milliseconds per scenario, seven times the parse itself. But most repeated
sub-messages in WOMD have one of a few exact byte layouts: an ``ObjectState`` with all ten
fields set is always 59 bytes with its tags at fixed places, an invalid one usually carries
only ``center_z`` and ``valid``, a ``MapPoint`` is always ``x, y, z``. For those, the bytes
are read with one numpy gather into a structured dtype. Every element is checked: its length
and every tag byte must match the layout exactly, which makes the reading an exact parse of
that element. Elements that match no layout are handed back to the caller, who reads them
through the protobuf API, so correctness never depends on the fast path.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

_WIRE_VARINT, _WIRE_FIXED64, _WIRE_LEN, _WIRE_FIXED32 = 0, 1, 2, 5
_FIXED_SIZE = {"<f8": 8, "<f4": 4, "u1": 1}
_WIRE_TYPE = {"<f8": _WIRE_FIXED64, "<f4": _WIRE_FIXED32, "u1": _WIRE_VARINT}


@dataclass(frozen=True)
class Layout:
    """The exact bytes of one element of a repeated length-delimited field.

    Args:
        field_number: the repeated field's number in its parent message.
        members: ``(name, field_number, format)`` in wire order; format ``<f8`` (double),
            ``<f4`` (float) or ``u1`` (bool / small enum as a one-byte varint).
    """

    field_number: int
    members: tuple[tuple[str, int, str], ...]

    @property
    def payload_size(self) -> int:
        return sum(1 + _FIXED_SIZE[fmt] for _, _, fmt in self.members)

    @property
    def element_size(self) -> int:
        return 2 + self.payload_size  # one tag byte and a one-byte length

    def dtype(self) -> np.dtype:
        """A structured dtype that reads the members out of one element's bytes."""
        names, formats, offsets = [], [], []
        pos = 2
        for name, _, fmt in self.members:
            names.append(name)
            formats.append(fmt)
            offsets.append(pos + 1)
            pos += 1 + _FIXED_SIZE[fmt]
        return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": pos})

    def tag_positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Byte positions in the element that hold framing or tags, and their values."""
        positions, values = [0, 1], [(self.field_number << 3) | _WIRE_LEN, self.payload_size]
        pos = 2
        for _, number, fmt in self.members:
            positions.append(pos)
            values.append((number << 3) | _WIRE_TYPE[fmt])
            pos += 1 + _FIXED_SIZE[fmt]
        return np.asarray(positions), np.asarray(values, dtype=np.uint8)

    def varint_positions(self) -> list[int]:
        positions, pos = [], 2
        for _, _, fmt in self.members:
            if fmt == "u1":
                positions.append(pos + 1)
            pos += 1 + _FIXED_SIZE[fmt]
        return positions


def read_varint(buf: bytes, pos: int, end: int | None = None) -> tuple[int, int]:
    """Returns ``(value, next_pos)``; raises ``ValueError`` on a varint past ``end``."""
    end = len(buf) if end is None else end
    result = 0
    shift = 0
    while True:
        if pos >= end or shift > 63:
            raise ValueError("malformed varint")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if byte < 0x80:
            return result, pos
        shift += 7


def _fields(buf: bytes, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """``(field_number, tag_start, value_start, value_end)`` of each top-level field of the
    message in ``buf[start:end]``, in wire order (a varint's value span is its bytes)."""
    pos = start
    while pos < end:
        tag_start = pos
        key = buf[pos]
        if key < 0x80:  # one-byte keys: every field number below 16
            pos += 1
        else:
            key, pos = read_varint(buf, pos, end)
        wire = key & 7
        value_start = pos
        if wire == _WIRE_VARINT:  # skipped, not read: its last byte is below 0x80
            while pos < end and buf[pos] >= 0x80:
                pos += 1
            pos += 1
        elif wire == _WIRE_FIXED64:
            pos += 8
        elif wire == _WIRE_FIXED32:
            pos += 4
        elif wire == _WIRE_LEN:
            size = buf[pos]
            if size < 0x80:
                pos += 1
            elif pos + 1 < end and buf[pos + 1] < 0x80:  # two bytes: up to 16 KiB
                size = (size & 0x7F) | (buf[pos + 1] << 7)
                pos += 2
            else:
                size, pos = read_varint(buf, pos, end)
            value_start = pos
            pos += size
        else:
            raise ValueError(f"unsupported wire type {wire}")
        if pos > end:
            raise ValueError("a field runs past the end of its message")
        yield key >> 3, tag_start, value_start, pos


def find_field(buf: bytes, field_number: int, start: int = 0, end: int | None = None) -> int:
    """Byte position of the first tag of ``field_number`` in the message ``buf[start:end]``,
    or -1.

    Walks the top-level fields of that one message, so it never mistakes payload bytes for
    a tag; -1 also where it cannot follow them (a group), so the API reads that part.
    """
    try:
        for number, tag_start, _, _ in _fields(buf, start, len(buf) if end is None else end):
            if number == field_number:
                return tag_start
    except ValueError:
        pass
    return -1


def find_value(buf: bytes, field_number: int, start: int, end: int) -> tuple[int, int]:
    """The value span of the first ``field_number`` in the message ``buf[start:end]``, or
    ``(-1, -1)`` (also where the walk cannot follow the fields): for a sub-message, where
    its own fields lie in ``buf``."""
    try:
        for number, _, value_start, value_end in _fields(buf, start, end):
            if number == field_number:
                return value_start, value_end
    except ValueError:
        pass
    return -1, -1


def value_spans(buf: bytes, *field_numbers: int) -> dict[int, list[tuple[int, int]]]:
    """The value spans of every occurrence of each of ``field_numbers`` in the message
    ``buf``, in wire order, from one walk: for a repeated sub-message, element ``i``'s bytes
    are ``buf[a:b]`` of span ``i``. This is how a record's parts are read without
    re-serialising them.

    Bytes this walk cannot follow (a group, which protobuf accepts as an unknown field) give
    no spans: the caller then reads those parts through the protobuf API."""
    spans: dict[int, list[tuple[int, int]]] = {number: [] for number in field_numbers}
    try:
        for number, _, a, b in _fields(buf, 0, len(buf)):
            if number in spans:
                spans[number].append((a, b))
    except ValueError:
        return {number: [] for number in field_numbers}
    return spans


def chain_starts(buf: bytes, firsts: np.ndarray, count: int) -> np.ndarray:
    """Starts of ``count`` consecutive length-delimited elements, for many runs at once.

    ``firsts`` holds the start of each run (``(R,)``, -1 for none); the result is
    ``(R, count)``. Each start is the previous one plus 2 plus the length byte it finds.
    Starts are only exact while every earlier element of the run has been verified, which
    :func:`exact_prefix` applies after :func:`gather`.
    """
    end = len(buf)
    # Two zero bytes past the end make every step in-bounds: a run that leaves the buffer
    # parks at ``end``, which gather() treats as no element.
    raw = np.frombuffer(buf + b"\0\0", dtype=np.uint8)
    starts = np.empty((firsts.shape[0], count), dtype=np.int64)
    pos = np.where(firsts >= 0, firsts, end).astype(np.int64)
    for step in range(count):
        starts[:, step] = pos
        pos = np.minimum(pos + 2 + raw[pos + 1], end)
    starts[starts >= end] = -1
    return starts


def gather(
    buf: bytes,
    starts: np.ndarray,
    layouts: Sequence[Layout],
    columns: dict[str, np.ndarray],
) -> np.ndarray:
    """Decodes the elements at ``starts`` (``(n,)``, -1 for none) that match a layout.

    The members of a matched element are written into ``columns[name][i]``.

    Returns:
        ``(n,)`` int8: the index of the layout element ``i`` matched, or -1.
    """
    raw = np.frombuffer(buf, dtype=np.uint8)
    which = np.full(starts.shape[0], -1, dtype=np.int8)
    inside = (starts >= 0) & (starts + 1 < raw.shape[0])
    lengths = np.where(inside, raw[np.where(inside, starts + 1, 0)], -1)
    for k, layout in enumerate(layouts):
        size = layout.element_size
        candidates = np.flatnonzero(
            (which < 0) & (lengths == layout.payload_size) & (starts + size <= raw.shape[0])
        )
        if candidates.size == 0:
            continue
        windows = np.lib.stride_tricks.sliding_window_view(raw, size)  # a view, no copy
        rows = windows[starts[candidates]]  # (c, element_size) bytes
        positions, expected = layout.tag_positions()
        ok = np.all(rows[:, positions] == expected, axis=1)
        for position in layout.varint_positions():
            ok &= rows[:, position] < 0x80  # one-byte varints only
        if not ok.all():  # the usual case copies nothing more
            candidates, rows = candidates[ok], rows[ok]
        which[candidates] = k
        records = rows.view(layout.dtype()).reshape(-1)
        every = candidates.size == starts.shape[0]  # then candidates is arange(n)
        for name, _, _ in layout.members:
            if every:
                columns[name][:] = records[name]
            else:
                columns[name][candidates] = records[name]
    return which


def exact_prefix(which: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Elements decoded exactly: matched, and so was every earlier element of their list.

    Args:
        which: ``(n,)`` from :func:`gather`, elements list after list.
        offsets: ``(num_lists + 1,)`` where each list starts in ``which``.
    """
    failures = np.cumsum(which < 0)
    before = np.concatenate([[0], failures])[offsets[:-1]]
    owner = np.repeat(np.arange(offsets.shape[0] - 1), np.diff(offsets))
    exact: np.ndarray = (failures - before[owner]) == 0
    return exact
