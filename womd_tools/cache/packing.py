"""Routes as the cache stores them: only the route slots that hold a route.

Readers see ``routes`` ``(S, R, P, 8)`` float16 and ``routes_valid`` ``(S, R, P)`` per window
(``layout.cache_layout``). Most slots are empty (an agent has 1-2 of its 4 routes, padding
slots none), and the last three channels are small whole numbers, so on disk a shard holds
instead:

- ``route_slot`` ``(S, R)`` int32 per window: the row of ``route_points`` of each route
  slot, -1 for an empty one (rows count from the shard's first window);
- ``route_points`` ``(P, 5)`` float16 per route: x, y, heading, curvature, speed limit;
- ``route_flags`` ``(P,)`` uint8 per route: signal state (bits 0-3), stop sign (bit 4),
  stop point (bit 5);
- ``route_length`` int16 per route: its valid waypoints, which always come first (routes
  are resampled from their start until their lanes end).

:func:`unpack_routes` gives back exactly the arrays :func:`pack_routes` was given: every
value of the packed channels is a whole number the bits hold, and invalid waypoints are
zeros. The saving is measured in ``bench/README.md`` (``bench/prep.py``).
"""

from __future__ import annotations

import numpy as np

from womd_tools.cache.layout import ROUTE_CHANNELS, ArraySpec, RouteChannel, cache_layout
from womd_tools.maps.context import MapConfig
from womd_tools.windows.extract import WindowConfig

PACKED = ("routes", "routes_valid")  # the reader's arrays that are stored packed
POINT_CHANNELS = 5  # RouteChannel X .. SPEED_LIMIT_MPS stay float16
_FLAGS = (  # (channel, bit shift, bits)
    (RouteChannel.SIGNAL_STATE, 0, 4),
    (RouteChannel.STOP_SIGN, 4, 1),
    (RouteChannel.STOP_POINT, 5, 1),
)

# Every flags byte's channel values, so that unpacking is one lookup: (256, len(_FLAGS)),
# the channels after the points' (checked below).
assert [channel for channel, _, _ in _FLAGS] == list(range(POINT_CHANNELS, len(RouteChannel)))
_FLAG_VALUES = np.stack(
    [(np.arange(256) >> shift) & (2**bits - 1) for _, shift, bits in _FLAGS], axis=-1
).astype(np.float16)


def stored_layout(windows: WindowConfig, maps: MapConfig) -> list[ArraySpec]:
    """The files of a cache shard: the reader's arrays, the routes packed."""
    s, r, p = windows.num_slots, maps.routes.max_routes, maps.routes.num_points
    flags = tuple(f"{c.name.lower()}:{shift}+{bits}" for c, shift, bits in _FLAGS)
    return [
        *(spec for spec in cache_layout(windows, maps) if spec.name not in PACKED),
        ArraySpec("route_slot", (s, r), "int32", (), "row of route_points, -1 none"),
        ArraySpec(
            "route_points",
            (p, POINT_CHANNELS),
            "float16",
            ROUTE_CHANNELS[:POINT_CHANNELS],
            per="route",
        ),
        ArraySpec("route_flags", (p,), "uint8", flags, "channel:bit+bits", per="route"),
        ArraySpec("route_length", (), "int16", (), "valid waypoints, first", per="route"),
    ]


def pack_routes(routes: np.ndarray, valid: np.ndarray, first_row: int) -> dict[str, np.ndarray]:
    """``routes`` ``(W, S, R, P, 8)`` and ``valid`` ``(W, S, R, P)`` of a batch of windows whose
    first route gets row ``first_row`` of the shard."""
    held = valid.any(axis=-1)
    slot = np.full(held.shape, -1, np.int32)
    slot[held] = first_row + np.arange(int(held.sum()), dtype=np.int32)
    kept, kept_valid = routes[held], valid[held]  # (N, P, 8), (N, P)
    length = kept_valid.sum(axis=-1)
    if not np.array_equal(kept_valid, np.arange(valid.shape[-1]) < length[:, None]):
        raise ValueError("cache: a route's valid waypoints do not all come first")
    flags = np.zeros(kept.shape[:2], np.uint8)
    for channel, shift, bits in _FLAGS:
        values = kept[..., channel]
        # numpy computes in float16 slowly: convert once, then compare whole numbers.
        whole = values.astype(np.int16)
        if np.any((whole < 0) | (whole >= 2**bits)) or not np.array_equal(whole, values):
            name = channel.name.lower()
            raise ValueError(f"cache: route channel {name} outside 0..{2**bits - 1}")
        flags |= whole.astype(np.uint8) << shift
    if np.any(kept[~kept_valid]):
        raise ValueError("cache: an invalid route waypoint is not zero")
    return {
        "route_slot": slot,
        "route_points": np.ascontiguousarray(kept[..., :POINT_CHANNELS]),
        "route_flags": flags,
        "route_length": length.astype(np.int16),
    }


def unpack_routes(
    slot: np.ndarray, points: np.ndarray, flags: np.ndarray, length: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``routes`` and ``routes_valid`` of the windows whose ``route_slot`` rows are ``slot``
    ``(B, S, R)``, from their shard's ``route_points``, ``route_flags``, ``route_length``."""
    p = points.shape[1]
    held = slot >= 0
    rows = slot[held]
    routes = np.zeros((*slot.shape, p, len(RouteChannel)), np.float16)
    routes[held, :, :POINT_CHANNELS] = points[rows]
    routes[held, :, POINT_CHANNELS:] = np.take(_FLAG_VALUES, flags[rows], axis=0)
    valid = np.zeros((*slot.shape, p), bool)
    valid[held] = np.arange(p) < length[rows][:, None]
    return routes, valid
