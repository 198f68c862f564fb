"""What the cache holds: every array's name, per-window shape, dtype and channels.

All positions are in the AV frame at the window's current step (origin at the AV, x along
its heading); headings are relative to the AV's; velocities are rotated into the frame.
Padding and invalid entries are zeros, with ``*_valid`` masks beside them. Map channels are
float16 (AV-frame coordinates within a few hundred metres keep ~0.1 m), agents float32.
"""

from __future__ import annotations

from dataclasses import dataclass

from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig

AGENT_CHANNELS = ("x", "y", "heading", "vx", "vy")
PLAN_CHANNELS = ("x", "y", "heading", "speed")
ROUTE_CHANNELS = (
    "x",
    "y",
    "heading",
    "curvature",
    "speed_limit_mps",
    "signal_state",
    "stop_sign",
    "stop_point",
)
CROSSWALK_CHANNELS = ("x", "y")
SIZE_CHANNELS = ("length", "width", "height")
POSE_CHANNELS = ("x", "y", "heading")


@dataclass(frozen=True, slots=True)
class ArraySpec:
    name: str
    shape: tuple[int, ...]  # per window
    dtype: str
    channels: tuple[str, ...] = ()
    doc: str = ""


def cache_layout(windows: WindowConfig, maps: MapConfig) -> list[ArraySpec]:
    s, th, tf = windows.num_slots, windows.history_steps, windows.future_steps
    r, p = maps.routes.max_routes, maps.routes.num_points
    c, q = maps.max_crosswalks, maps.crosswalk_points
    return [
        ArraySpec("agent_history", (s, th, 5), "float32", AGENT_CHANNELS, "slot 0 is the AV"),
        ArraySpec("agent_history_valid", (s, th), "bool"),
        ArraySpec("agent_future", (s, tf, 5), "float32", AGENT_CHANNELS, "ground truth"),
        ArraySpec("agent_future_valid", (s, tf), "bool"),
        ArraySpec("agent_type", (s,), "int8", (), "ObjectType"),
        ArraySpec("agent_valid", (s,), "bool"),
        ArraySpec("agent_size", (s, 3), "float32", SIZE_CHANNELS),
        ArraySpec("routes", (s, r, p, len(ROUTE_CHANNELS)), "float16", ROUTE_CHANNELS),
        ArraySpec("routes_valid", (s, r, p), "bool"),
        ArraySpec("crosswalks", (s, c, q, 2), "float16", CROSSWALK_CHANNELS),
        ArraySpec("crosswalks_valid", (s, c), "bool"),
        ArraySpec("plan_target", (tf, 4), "float32", PLAN_CHANNELS, "the AV's logged future"),
        ArraySpec("av_reference_route", (), "int8", (), "route index of slot 0, -1 none"),
        ArraySpec("lane_change", (2,), "bool", ("left", "right")),
        ArraySpec("irl_eligible", (), "bool"),
        ArraySpec("av_pose", (3,), "float64", POSE_CHANNELS, "global frame origin"),
    ]
