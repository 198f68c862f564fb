"""Packed routes: readers get exactly the arrays the builder made, from fewer bytes."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from womd_tools.cache.build import build_arrays
from womd_tools.cache.layout import RouteChannel
from womd_tools.cache.packing import pack_routes, unpack_routes
from womd_tools.cache.store import CacheSplit, cache_dir
from womd_tools.jobs.compose import compose


def test_readers_get_the_builders_dense_routes(synth_cache):
    """The truth is the dense arrays built again from the stage's own Parquet tables, not
    anything the packing computed."""
    settings = compose([f"input={synth_cache}", f"out={synth_cache}"])
    split = CacheSplit(cache_dir(synth_cache), "train")
    assert len(split) > 0
    got = split.rows(np.arange(len(split)))
    dense = []
    for shard in split.shard_names:
        tables = [
            pq.read_table(synth_cache / table / "split=train" / f"{shard}.parquet")
            for table in ("windows", "maps")
        ]
        dense.append(build_arrays(*tables, settings.windows, settings.maps))
    for name in ("routes", "routes_valid"):
        expected = np.concatenate([d[name] for d in dense])
        assert got[name].dtype == expected.dtype
        np.testing.assert_array_equal(got[name], expected)
    last = split.window(len(split) - 1)
    np.testing.assert_array_equal(last["routes"], dense[-1]["routes"][-1])
    np.testing.assert_array_equal(split.array("routes_valid"), got["routes_valid"])


def test_only_held_route_slots_are_stored(synth_cache):
    folder = next((cache_dir(synth_cache) / "split=train").iterdir())
    slot = np.load(folder / "route_slot.npy")
    points = np.load(folder / "route_points.npy")
    held = slot[slot >= 0]
    assert len(points) == held.size < slot.size
    np.testing.assert_array_equal(np.sort(held), np.arange(held.size))


def _routes(valid_points: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """One window, one slot, ``len(valid_points)`` routes of 6 waypoints."""
    r, p = len(valid_points), 6
    routes = np.zeros((1, 1, r, p, len(RouteChannel)), np.float16)
    valid = np.zeros((1, 1, r, p), bool)
    for k, n in enumerate(valid_points):
        valid[0, 0, k, :n] = True
        routes[0, 0, k, :n, RouteChannel.X] = np.arange(n) + 0.5
        routes[0, 0, k, :n, RouteChannel.SIGNAL_STATE] = 7
        routes[0, 0, k, :n, RouteChannel.STOP_POINT] = 1
    return routes, valid


def test_a_round_trip_keeps_empty_slots_and_flags():
    routes, valid = _routes([6, 0, 2])
    packed = pack_routes(routes, valid, first_row=10)
    np.testing.assert_array_equal(packed["route_slot"], [[[10, -1, 11]]])
    np.testing.assert_array_equal(packed["route_length"], [6, 2])
    # Rows of the shard: the two held routes sit at rows 10 and 11 of its files.
    files = {
        k: np.concatenate([np.zeros((10, *v.shape[1:]), v.dtype), v])
        for k, v in packed.items()
        if k != "route_slot"
    }
    back, back_valid = unpack_routes(
        packed["route_slot"], files["route_points"], files["route_flags"], files["route_length"]
    )
    np.testing.assert_array_equal(back, routes)
    np.testing.assert_array_equal(back_valid, valid)


def test_what_the_packing_cannot_hold_is_refused():
    routes, valid = _routes([4])
    gap = valid.copy()
    gap[0, 0, 0, 1] = False
    with pytest.raises(ValueError, match="valid waypoints do not all come first"):
        pack_routes(routes, gap, 0)
    wide = routes.copy()
    wide[0, 0, 0, 0, RouteChannel.SIGNAL_STATE] = 16
    with pytest.raises(ValueError, match=r"signal_state outside 0\.\.15"):
        pack_routes(wide, valid, 0)
