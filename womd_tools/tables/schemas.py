"""The ``pyarrow`` schema of every output table, in one place.

Array columns are fixed-size lists (nested for ``(slots, steps)``), never blobs, so polars
reads them as ``Array`` columns and DuckDB as fixed-size arrays. Sizes come from the window
settings; schema metadata carries the schema version, the config hash and the source.
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from womd_tools.maps.context import WAYPOINT_CHANNELS, MapConfig
from womd_tools.windows.extract import STATE_CHANNELS, WindowConfig

SCHEMA_VERSION = "3"  # 2: av_reference_reason, plausibility flags; 3: routes_same_road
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
        # windows.plausibility.Implausible bits: 1 speed, 2 position jump, 4 acceleration
        pa.field("agent_implausible", pa.list_(pa.int8(), s), nullable=False),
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


_ARROW_TYPES = {
    "float64": pa.float64(),
    "float32": pa.float32(),
    "int8": pa.int8(),
    "int64": pa.int64(),
    "bool": pa.bool_(),
}


def arrow_type(dtype: type) -> pa.DataType:
    return _ARROW_TYPES[np.dtype(dtype).name]


def nested(value_type: pa.DataType, *sizes: int) -> pa.DataType:
    """Fixed-size lists nested outermost first: ``nested(t, S, R, P)`` is ``[S][R][P]``."""
    for size in reversed(sizes):
        value_type = pa.list_(value_type, size)
    return value_type


def maps_schema(windows: WindowConfig, maps: MapConfig) -> pa.Schema:
    """One row per window (joins ``windows`` on scenario_id, window_index): per slot routes
    ``[S][R][P]`` with waypoint channels, crosswalks ``[S][C][Q]``, AV options and filters."""
    s, r, p = windows.num_slots, maps.routes.max_routes, maps.routes.num_points
    c, q = maps.max_crosswalks, maps.crosswalk_points
    fields = [
        pa.field("scenario_id", pa.string(), nullable=False),
        pa.field("window_index", pa.int16(), nullable=False),
        pa.field("av_mean_speed_mps", pa.float32()),
        pa.field("av_reference_route", pa.int8(), nullable=False),
        pa.field("av_reference_reason", pa.int8(), nullable=False),
        pa.field("can_change_left", pa.bool_(), nullable=False),
        pa.field("can_change_right", pa.bool_(), nullable=False),
        pa.field("lane_change_possible", pa.bool_(), nullable=False),
        pa.field("irl_eligible", pa.bool_(), nullable=False),
        pa.field("route_count", nested(pa.int8(), s), nullable=False),
        # candidates dropped as the same road as a kept route (a longer one, or in step)
        pa.field("routes_same_road", nested(pa.int8(), s), nullable=False),
        pa.field("no_route_reason", nested(pa.int8(), s), nullable=False),
        pa.field("route_start_kind", nested(pa.int8(), s, r), nullable=False),
    ]
    fields += [
        pa.field(f"route_{name}", nested(arrow_type(dtype), s, r, p), nullable=False)
        for name, dtype in WAYPOINT_CHANNELS.items()
    ]
    fields += [
        pa.field("crosswalk_count", nested(pa.int8(), s), nullable=False),
        pa.field("crosswalk_id", nested(pa.int64(), s, c), nullable=False),
        pa.field("crosswalk_x", nested(pa.float64(), s, c, q), nullable=False),
        pa.field("crosswalk_y", nested(pa.float64(), s, c, q), nullable=False),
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
