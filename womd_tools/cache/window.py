"""The one window builder: a scenario (decoded from a record, or a state a simulation has
just made) to the cache's arrays, with the settings of a cache layout, in memory.

The prep stages call the same two row functions (:func:`window_rows`, :func:`map_rows`)
and write their rows to Parquet, from which the cache stage builds its arrays with
:func:`womd_tools.cache.build.build_arrays`; the closed loop calls :func:`build_windows`
and writes nothing. ``layout.json`` records the :class:`WindowSettings` a cache was made
with (:meth:`womd_tools.cache.store.Layout.window_settings`), so a consumer of a cache
builds windows exactly as its network was trained on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from womd_tools.cache.build import build_arrays
from womd_tools.configs import typed
from womd_tools.maps.context import MapConfig, map_context
from womd_tools.scenario.types import Scenario
from womd_tools.tables.window_table import maps_table, windows_table
from womd_tools.windows.extract import WindowConfig, Windows, windows_from_scenario


@dataclass(frozen=True, slots=True)
class WindowSettings:
    """What the cache's arrays depend on: the ``windows:`` and ``maps:`` settings."""

    windows: WindowConfig
    maps: MapConfig

    def record(self) -> dict[str, Any]:
        return {"windows": self.windows.record(), "maps": asdict(self.maps)}

    @classmethod
    def of(cls, raw: dict[str, Any], where: str) -> WindowSettings:
        return cls(
            WindowConfig.of(raw["windows"], f"{where}: windows"),
            typed(MapConfig, raw["maps"], f"{where}: maps"),
        )


def window_rows(
    scenario: Scenario, windows: Windows, cfg: WindowConfig, source_path: str, record: int
) -> pa.Table:
    """The windows stage's rows: one per window."""
    return windows_table(scenario, windows, cfg, source_path, record)


def map_rows(scenario: Scenario, windows: Windows, cfg: WindowConfig, maps: MapConfig) -> pa.Table:
    """The maps stage's rows: every agent's routes and crosswalks, the AV's flags."""
    return maps_table(scenario, windows, map_context(scenario, windows, maps), cfg, maps)


@dataclass(frozen=True, slots=True)
class BuiltWindows:
    windows: Windows  # which track sits in which slot, the AV's pose
    arrays: dict[str, np.ndarray]  # the cache's arrays, one row per window


def build_windows(
    scenario: Scenario,
    settings: WindowSettings,
    at: Sequence[int] | None = None,
    source: tuple[str, int] = ("memory", 0),
) -> BuiltWindows:
    """The cache's arrays of ``scenario``'s windows (every window on the grid, or those
    whose current steps are ``at``), as the cache stage would build them."""
    w = settings.windows
    windows = windows_from_scenario(scenario, w, at)
    rows = window_rows(scenario, windows, w, *source)
    maps = map_rows(scenario, windows, w, settings.maps)
    return BuiltWindows(windows, build_arrays(rows, maps, w, settings.maps))
