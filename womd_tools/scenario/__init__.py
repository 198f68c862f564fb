"""Typed WOMD scenarios: enums, array dataclasses, and the factories that build them."""

from womd_tools.scenario.decode import scenario_from_bytes, scenario_from_proto
from womd_tools.scenario.source import Source
from womd_tools.scenario.types import (
    Lanes,
    MapFeatures,
    Polylines,
    Ragged,
    Scenario,
    SignalStates,
    StopSigns,
    Tracks,
)

__all__ = [
    "Lanes",
    "MapFeatures",
    "Polylines",
    "Ragged",
    "Scenario",
    "SignalStates",
    "Source",
    "StopSigns",
    "Tracks",
    "scenario_from_bytes",
    "scenario_from_proto",
]
