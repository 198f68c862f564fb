"""The maps stage: per window every agent's routes and crosswalks, the AV reference route,
lane-change options and filter flags (``womd_tools/maps``)."""

from __future__ import annotations

import pyarrow as pa

from womd_tools.cache.window import map_rows
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.stage import Stage
from womd_tools.scenario.types import Scenario
from womd_tools.tables.schemas import maps_schema
from womd_tools.windows.extract import Windows


def _rows(
    scenario: Scenario, windows: Windows, s: PrepSettings, source_path: str, record_index: int
) -> pa.Table:
    return map_rows(scenario, windows, s.windows, s.maps)


STAGE = Stage(
    name="maps",
    upstream=("windows",),
    hash_settings=("maps", "parquet"),
    schema=lambda s: maps_schema(s.windows, s.maps),
    rows=_rows,
)
