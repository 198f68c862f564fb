"""The ``pyarrow`` schema of every output table, in one place.

Array columns are fixed-size lists (nested for ``(slots, steps)``), never blobs, so polars
reads them as ``Array`` columns and DuckDB as fixed-size arrays. Sizes come from the window
settings; schema metadata carries the schema version, the config hash and the source.
"""

from __future__ import annotations

import pyarrow as pa

from womd_tools.windows.extract import STATE_CHANNELS, WindowConfig

SCHEMA_VERSION = "1"
SPLIT_COLUMN = "split"  # hive partition key: <out>/<table>/split=<name>/...


def _grid(value_type: pa.DataType, slots: int, steps: int) -> pa.DataType:
    return pa.list_(pa.list_(value_type, steps), slots)


def windows_schema(cfg: WindowConfig) -> pa.Schema:
    """One row per window. ``S = 1 + N`` slots (slot 0 the AV), ``T_h`` / ``T_f`` steps."""
    s, th, tf = cfg.num_slots, cfg.history_steps, cfg.future_steps
    channel_type = {"x": pa.float64(), "y": pa.float64()}
    fields = [
        pa.field("scenario_id", pa.string(), nullable=False),
        pa.field("window_index", pa.int16(), nullable=False),
        pa.field("current_step", pa.int16(), nullable=False),
        pa.field("av_x", pa.float64(), nullable=False),
        pa.field("av_y", pa.float64(), nullable=False),
        pa.field("av_heading", pa.float32(), nullable=False),
        pa.field(
            "av_mean_speed_mps", pa.float32(), metadata={"doc": "mean AV speed, valid future"}
        ),
        pa.field("num_agents", pa.int16(), nullable=False),  # other agents, AV excluded
        pa.field("num_vehicles", pa.int16(), nullable=False),
        pa.field("num_pedestrians", pa.int16(), nullable=False),
        pa.field("num_cyclists", pa.int16(), nullable=False),
        pa.field("source_path", pa.string(), nullable=False),
        pa.field("source_record", pa.int32(), nullable=False),
        pa.field("agent_id", pa.list_(pa.int64(), s), nullable=False),
        pa.field("agent_type", pa.list_(pa.int8(), s), nullable=False),
        pa.field("agent_valid", pa.list_(pa.bool_(), s), nullable=False),
        pa.field("agent_length", pa.list_(pa.float32(), s), nullable=False),
        pa.field("agent_width", pa.list_(pa.float32(), s), nullable=False),
        pa.field("agent_height", pa.list_(pa.float32(), s), nullable=False),
    ]
    for part, steps in (("history", th), ("future", tf)):
        for channel in STATE_CHANNELS:
            value_type = channel_type.get(channel, pa.float32())
            fields.append(pa.field(f"{part}_{channel}", _grid(value_type, s, steps), False))
        fields.append(pa.field(f"{part}_valid", _grid(pa.bool_(), s, steps), nullable=False))
    fields += [
        pa.field("signal_lane_id", pa.list_(pa.int64()), nullable=False),
        pa.field("signal_state", pa.list_(pa.int8()), nullable=False),
    ]
    return pa.schema(fields)


QUARANTINE_SCHEMA = pa.schema(
    [
        pa.field("source_path", pa.string(), nullable=False),
        pa.field("source_record", pa.int32(), nullable=False),
        pa.field("source_offset", pa.int64(), nullable=False),
        pa.field("error_type", pa.string(), nullable=False),
        pa.field("problem", pa.string(), nullable=False),
    ]
)


def with_metadata(schema: pa.Schema, *, config_hash: str, source: str) -> pa.Schema:
    return schema.with_metadata(
        {"schema_version": SCHEMA_VERSION, "config_hash": config_hash, "source": source}
    )
