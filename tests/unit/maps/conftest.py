"""The real WOMD sample, decoded, windowed and given its map context once per session."""

from __future__ import annotations

import pytest

from womd_tools.maps.context import MapConfig, map_context
from womd_tools.maps.lane_graph import lane_graph
from womd_tools.scenario import scenario_from_bytes
from womd_tools.windows import WindowConfig, windows_from_scenario


@pytest.fixture(scope="session")
def scenario(scenario_bytes):
    return scenario_from_bytes(scenario_bytes)


@pytest.fixture(scope="session")
def graph(scenario):
    return lane_graph(scenario)


@pytest.fixture(scope="session")
def windows(scenario):
    return windows_from_scenario(scenario, WindowConfig())


@pytest.fixture(scope="session")
def context(scenario, windows):
    return map_context(scenario, windows, MapConfig())
