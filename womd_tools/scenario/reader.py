"""Reading scenarios from TFRecord files, one result per record, bad records reported.

Both WOMD layouts are read: ``scenario`` (``Scenario`` protos, the default of the motion
dataset) and ``tf_example`` (its flattened ``tf.train.Example`` rendering). With
``layout="auto"`` the layout is decided per file from its first record.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import pyarrow.fs as pafs

from womd_tools.errors import FramingError, RecordError
from womd_tools.io.fs import PathLike
from womd_tools.io.tfrecord import DEFAULT_MAX_RECORD_BYTES, TFRecordReader
from womd_tools.scenario.decode import scenario_from_bytes
from womd_tools.scenario.example_proto import example_class
from womd_tools.scenario.source import Source
from womd_tools.scenario.tf_example import scenario_from_example_bytes
from womd_tools.scenario.types import Scenario

LayoutName = Literal["auto", "scenario", "tf_example"]
LAYOUTS = ("auto", "scenario", "tf_example")


@dataclass(frozen=True, slots=True)
class ScenarioRecord:
    """The outcome of one record: a scenario, or the error that names what is wrong."""

    path: str
    record_index: int
    offset: int
    num_bytes: int
    scenario: Scenario | None = None
    error: RecordError | None = None


def detect_layout(data: bytes) -> Literal["scenario", "tf_example"]:
    """``tf_example`` if the record is an Example with a ``scenario/id``, else ``scenario``."""
    try:
        example = example_class().FromString(data)
    except Exception:  # not an Example at all
        return "scenario"
    return "tf_example" if "scenario/id" in example.features.feature else "scenario"


def decode_record(
    data: bytes, layout: Literal["scenario", "tf_example"], source: Source
) -> Scenario:
    if layout == "tf_example":
        return scenario_from_example_bytes(data, source)
    return scenario_from_bytes(data, source)


def read_scenarios(
    path: PathLike,
    *,
    layout: LayoutName | str = "auto",
    filesystem: pafs.FileSystem | None = None,
    max_record_bytes: int = DEFAULT_MAX_RECORD_BYTES,
) -> Iterator[ScenarioRecord]:
    """Yields one :class:`ScenarioRecord` per record of ``path``, good or bad.

    Raises:
        InputError: the file is missing or cannot be opened.
        ValueError: ``layout`` is not one of :data:`LAYOUTS`.
    """
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {LAYOUTS}, got {layout!r}")
    reader = TFRecordReader(path, filesystem=filesystem, max_record_bytes=max_record_bytes)
    chosen: Literal["scenario", "tf_example"] | None = (
        None if layout == "auto" else "tf_example" if layout == "tf_example" else "scenario"
    )
    for item in reader.scan():
        if isinstance(item, FramingError):
            yield ScenarioRecord(reader.path, item.record_index, item.offset, 0, error=item)
            continue
        if chosen is None:
            chosen = detect_layout(item.data)
        source = Source(reader.path, item.index, item.offset)
        base = (reader.path, item.index, item.offset, len(item.data))
        try:
            yield ScenarioRecord(*base, scenario=decode_record(item.data, chosen, source))
        except RecordError as err:
            yield ScenarioRecord(*base, error=err)
