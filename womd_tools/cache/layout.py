"""What the cache holds: every array's name, per-window shape, dtype and channels.

All positions are in the AV frame at the window's current step (origin at the AV, x along
its heading); headings are relative to the AV's; velocities are rotated into the frame.
Padding and invalid entries are zeros, with ``*_valid`` masks beside them. Map channels are
float16 (AV-frame coordinates within a few hundred metres keep ~0.1 m), agents float32.

Channels are named by index enums (``routes[..., RouteChannel.SPEED_LIMIT_MPS]``), never by
bare numbers; ``layout.json`` writes the same names, and readers check them.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

from womd_tools.behaviour.frenet import PlanChannel
from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig


class AgentChannel(IntEnum):
    """``agent_history`` / ``agent_future`` ``(..., 5)``."""

    X = 0
    Y = 1
    HEADING = 2
    VX = 3
    VY = 4


class RouteChannel(IntEnum):
    """``routes`` ``(..., P, 8)``: waypoint attributes."""

    X = 0
    Y = 1
    HEADING = 2
    CURVATURE = 3
    SPEED_LIMIT_MPS = 4
    SIGNAL_STATE = 5
    STOP_SIGN = 6
    STOP_POINT = 7


class SizeChannel(IntEnum):
    LENGTH = 0
    WIDTH = 1
    HEIGHT = 2


class LaneChangeChannel(IntEnum):
    LEFT = 0
    RIGHT = 1


def _names(channels: type[IntEnum]) -> tuple[str, ...]:
    return tuple(c.name.lower() for c in channels)


AGENT_CHANNELS = _names(AgentChannel)
PLAN_CHANNELS = _names(PlanChannel)
ROUTE_CHANNELS = _names(RouteChannel)
CROSSWALK_CHANNELS = ("x", "y")
SIZE_CHANNELS = _names(SizeChannel)
POSE_CHANNELS = ("x", "y", "heading")


@dataclass(frozen=True, slots=True)
class ArraySpec:
    name: str
    shape: tuple[int, ...]  # per row: a window, or (``per="route"``) a stored route
    dtype: str
    channels: tuple[str, ...] = ()
    doc: str = ""
    per: str = "window"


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
        ArraySpec("lane_change", (2,), "bool", _names(LaneChangeChannel)),
        ArraySpec("irl_eligible", (), "bool"),
        ArraySpec("av_pose", (3,), "float64", POSE_CHANNELS, "global frame origin"),
    ]
