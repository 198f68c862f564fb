"""Building one shard's cache arrays from its ``windows`` and ``maps`` Parquet rows."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from womd_tools.cache.layout import ROUTE_CHANNELS, cache_layout
from womd_tools.geometry import to_frame, wrap_angle
from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig


def column(table: pa.Table, name: str) -> np.ndarray:
    """A (nested) fixed-size-list column as one numpy array ``(rows, *sizes)``."""
    array = table.column(name).combine_chunks()
    sizes = []
    while pa.types.is_fixed_size_list(array.type):
        sizes.append(array.type.list_size)
        whole = array.offset == 0 and len(array.values) == len(array) * array.type.list_size
        # an unsliced list array's values are its flattening (flatten() would also load
        # pyarrow.compute, a twentieth of a second, the first time)
        array = array.values if whole and array.null_count == 0 else array.flatten()
    values = array.to_numpy(zero_copy_only=False)
    shaped: np.ndarray = values.reshape(table.num_rows, *sizes)
    return shaped


def in_av_frames(x: np.ndarray, y: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global ``x, y`` (``(W, ...)``) into each window's AV frame (``pose`` ``(W, 3)``)."""
    shape = (-1,) + (1,) * (x.ndim - 1)
    x0, y0, heading = (pose[:, k].reshape(shape) for k in range(3))
    return to_frame(x, y, x0, y0, heading)


def _keys(table: pa.Table) -> list[tuple[str, int]]:
    return list(
        zip(
            table.column("scenario_id").to_pylist(),
            table.column("window_index").to_pylist(),
            strict=True,
        )
    )


def same_windows(windows: pa.Table, maps: pa.Table) -> bool:
    """Whether ``maps`` holds exactly ``windows``' windows, in the same order."""
    return _keys(windows) == _keys(maps)


def _aligned(maps: pa.Table, windows: pa.Table) -> pa.Table:
    """``maps`` rows in the order of ``windows`` rows (both come from one shard pass)."""
    if same_windows(windows, maps):
        return maps
    order = {key: i for i, key in enumerate(_keys(maps))}
    missing = [key for key in _keys(windows) if key not in order]
    if missing:
        raise ValueError(f"maps table lacks window {missing[0]}; rebuild the maps stage")
    return maps.take(pa.array([order[key] for key in _keys(windows)], pa.int64()))


def _stacked(channels: list[np.ndarray], dtype: type[np.generic]) -> np.ndarray:
    """``np.stack(channels, axis=-1).astype(dtype)`` without the intermediate stack: each
    channel is cast once, as it is copied in (the same rounding)."""
    out = np.empty((*channels[0].shape, len(channels)), dtype)
    for k, values in enumerate(channels):
        out[..., k] = values
    return out


def build_arrays(
    windows: pa.Table, maps: pa.Table, cfg: WindowConfig, map_cfg: MapConfig
) -> dict[str, np.ndarray]:
    """The cache arrays of every window, in the order of ``windows`` rows."""
    maps = _aligned(maps, windows)
    pose = np.stack(
        [column(windows, "av_x"), column(windows, "av_y"), column(windows, "av_heading")], axis=1
    ).astype(np.float64)
    out: dict[str, np.ndarray] = {}
    for part in ("history", "future"):
        valid = column(windows, f"{part}_valid")
        x, y = in_av_frames(column(windows, f"{part}_x"), column(windows, f"{part}_y"), pose)
        heading = wrap_angle(column(windows, f"{part}_heading") - pose[:, 2, None, None])
        vx, vy = column(windows, f"{part}_vx"), column(windows, f"{part}_vy")
        vx, vy = to_frame(vx, vy, 0.0, 0.0, pose[:, 2, None, None])  # turned, not moved
        states = _stacked([x, y, heading, vx, vy], np.float32)
        states[~valid] = 0.0
        out[f"agent_{part}"] = states
        out[f"agent_{part}_valid"] = valid
    out["agent_type"] = column(windows, "agent_type").astype(np.int8)
    out["agent_valid"] = column(windows, "agent_valid")
    out["agent_size"] = np.stack(
        [column(windows, f"agent_{n}") for n in ("length", "width", "height")], axis=-1
    ).astype(np.float32)

    route_valid = column(maps, "route_valid")
    rx, ry = in_av_frames(column(maps, "route_x"), column(maps, "route_y"), pose)
    channels = {
        "x": rx,
        "y": ry,
        "heading": wrap_angle(column(maps, "route_heading") - pose[:, 2, None, None, None]),
    }
    for name in ROUTE_CHANNELS[3:]:
        channels[name] = column(maps, f"route_{name}")
    routes = _stacked([channels[n] for n in ROUTE_CHANNELS], np.float16)
    routes[~route_valid] = 0.0
    out["routes"] = routes
    out["routes_valid"] = route_valid
    cx, cy = in_av_frames(column(maps, "crosswalk_x"), column(maps, "crosswalk_y"), pose)
    crosswalk_valid = column(maps, "crosswalk_id") >= 0
    crosswalks = np.stack([cx, cy], axis=-1)
    crosswalks[~crosswalk_valid] = 0.0
    out["crosswalks"] = crosswalks.astype(np.float16)
    out["crosswalks_valid"] = crosswalk_valid
    future = out["agent_future"][:, 0]  # (W, T_f, 5) of the AV
    speed = np.hypot(future[..., 3], future[..., 4])
    out["plan_target"] = np.concatenate([future[..., :3], speed[..., None]], axis=-1)
    out["av_reference_route"] = column(maps, "av_reference_route").astype(np.int8)
    out["lane_change"] = np.stack(
        [column(maps, "can_change_left"), column(maps, "can_change_right")], axis=1
    )
    out["irl_eligible"] = column(maps, "irl_eligible")
    out["av_pose"] = pose
    for spec in cache_layout(cfg, map_cfg):
        array = out[spec.name]
        if array.shape[1:] != spec.shape or array.dtype != np.dtype(spec.dtype):
            raise ValueError(f"cache array {spec.name}: {array.shape} {array.dtype} vs {spec}")
    return out
