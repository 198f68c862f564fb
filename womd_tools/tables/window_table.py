"""Windows (arrays) to a ``pyarrow`` table of :func:`windows_schema`, and splits."""

from __future__ import annotations

import hashlib

import numpy as np
import pyarrow as pa

from womd_tools.maps.context import WAYPOINT_CHANNELS, MapConfig, MapContext
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import Scenario
from womd_tools.tables.schemas import maps_schema, windows_schema
from womd_tools.windows.extract import STATE_CHANNELS, WindowConfig, Windows


def split_of(scenario_id: str, fractions: dict[str, float]) -> str:
    """The split of a scenario: a deterministic hash of its id against cumulative fractions."""
    digest = hashlib.sha256(scenario_id.encode()).digest()
    u = int.from_bytes(digest[:8], "big") / 2**64
    total = 0.0
    for name, fraction in fractions.items():
        total += fraction
        if u < total:
            return name
    return next(reversed(fractions))


def _fixed(values: np.ndarray, arrow_type: pa.DataType) -> pa.Array:
    """A ``(W, d1[, d2])`` array as fixed-size list array(s) of ``arrow_type`` leaves."""
    flat = pa.array(values.reshape(-1), type=arrow_type)
    for size in reversed(values.shape[1:]):
        flat = pa.FixedSizeListArray.from_arrays(flat, size)
    return flat


def windows_table(
    scenario: Scenario, windows: Windows, cfg: WindowConfig, source_path: str, source_record: int
) -> pa.Table:
    """One row per window, cast to :func:`windows_schema` (refusing data that does not fit)."""
    schema = windows_schema(cfg)
    w = windows.num_windows
    types = np.where(windows.slot_valid[:, 1:], windows.types[:, 1:], -1)
    t = windows.current_step.astype(np.int64)
    observed = scenario.signals.observed[t]  # (W, L)
    lanes = scenario.signals.lane_ids
    columns: dict[str, pa.Array] = {
        "scenario_id": pa.array([scenario.scenario_id] * w, pa.string()),
        "window_index": pa.array(windows.window_index, pa.int16()),
        "current_step": pa.array(windows.current_step, pa.int16()),
        "av_x": pa.array(windows.av_pose[:, 0]),
        "av_y": pa.array(windows.av_pose[:, 1]),
        "av_heading": pa.array(windows.av_pose[:, 2].astype(np.float32)),
        "av_mean_speed_mps": pa.array(windows.av_mean_speed_mps, from_pandas=True),
        "num_agents": pa.array(windows.slot_valid[:, 1:].sum(axis=1).astype(np.int16)),
        "num_vehicles": pa.array((types == ObjectType.VEHICLE).sum(axis=1).astype(np.int16)),
        "num_pedestrians": pa.array((types == ObjectType.PEDESTRIAN).sum(axis=1).astype(np.int16)),
        "num_cyclists": pa.array((types == ObjectType.CYCLIST).sum(axis=1).astype(np.int16)),
        "source_path": pa.array([source_path] * w, pa.string()),
        "source_record": pa.array([source_record] * w, pa.int32()),
        "agent_id": _fixed(windows.ids, pa.int64()),
        "agent_type": _fixed(windows.types, pa.int8()),
        "agent_valid": _fixed(windows.slot_valid, pa.bool_()),
        "agent_implausible": _fixed(windows.implausible, pa.int8()),
        "agent_length": _fixed(windows.size[:, :, 0], pa.float32()),
        "agent_width": _fixed(windows.size[:, :, 1], pa.float32()),
        "agent_height": _fixed(windows.size[:, :, 2], pa.float32()),
    }
    for part, states, valid in (
        ("history", windows.history, windows.history_valid),
        ("future", windows.future, windows.future_valid),
    ):
        for channel in STATE_CHANNELS:
            leaf = schema.field(f"{part}_{channel}").type.value_type.value_type
            columns[f"{part}_{channel}"] = _fixed(states[channel], leaf)
        columns[f"{part}_valid"] = _fixed(valid, pa.bool_())
    columns["signal_lane_id"] = pa.array(
        [lanes[row].tolist() for row in observed], pa.list_(pa.int64())
    )
    columns["signal_state"] = pa.array(
        [
            scenario.signals.states[step][row].tolist()
            for step, row in zip(t, observed, strict=True)
        ],
        pa.list_(pa.int8()),
    )
    return pa.table([columns[f.name] for f in schema], schema=schema)


def maps_table(
    scenario: Scenario, windows: Windows, context: MapContext, cfg: WindowConfig, maps: MapConfig
) -> pa.Table:
    """One row per window, cast to :func:`maps_schema`."""
    schema = maps_schema(cfg, maps)
    w = windows.num_windows
    columns: dict[str, pa.Array] = {
        "scenario_id": pa.array([scenario.scenario_id] * w, pa.string()),
        "window_index": pa.array(windows.window_index, pa.int16()),
        "av_mean_speed_mps": pa.array(windows.av_mean_speed_mps, from_pandas=True),
        "av_reference_route": pa.array(context.av_reference_route, pa.int8()),
        "av_reference_reason": pa.array(context.av_reference_reason, pa.int8()),
        "can_change_left": pa.array(context.can_change_left),
        "can_change_right": pa.array(context.can_change_right),
        "lane_change_possible": pa.array(context.lane_change_possible),
        "irl_eligible": pa.array(context.irl_eligible),
        "route_count": _fixed(context.route_count, pa.int8()),
        "routes_same_road": _fixed(context.routes_same_road, pa.int8()),
        "no_route_reason": _fixed(context.no_route_reason, pa.int8()),
        "route_start_kind": _fixed(context.route_start_kind, pa.int8()),
        "crosswalk_count": _fixed(context.crosswalk_count, pa.int8()),
        "crosswalk_id": _fixed(context.crosswalk_id, pa.int64()),
        "crosswalk_x": _fixed(context.crosswalk_xy[..., 0], pa.float64()),
        "crosswalk_y": _fixed(context.crosswalk_xy[..., 1], pa.float64()),
    }
    for name in WAYPOINT_CHANNELS:
        leaf = schema.field(f"route_{name}").type
        while pa.types.is_fixed_size_list(leaf):
            leaf = leaf.value_type
        columns[f"route_{name}"] = _fixed(context.waypoints[name], leaf)
    return pa.table([columns[f.name] for f in schema], schema=schema)
