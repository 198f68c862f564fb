"""The windows stage: 7 s windows (AV and its N nearest agents) of every scenario."""

from __future__ import annotations

import pyarrow as pa

from womd_tools.cache.window import window_rows
from womd_tools.jobs.config import PrepSettings
from womd_tools.jobs.stage import Stage
from womd_tools.scenario.types import Scenario
from womd_tools.tables.schemas import windows_schema
from womd_tools.windows.extract import Windows


def _rows(
    scenario: Scenario, windows: Windows, s: PrepSettings, source_path: str, record_index: int
) -> pa.Table:
    return window_rows(scenario, windows, s.windows, source_path, record_index)


STAGE = Stage(
    name="windows",
    hash_settings=("parquet",),  # the files' bytes depend on them; a change rewrites them
    schema=lambda s: windows_schema(s.windows),
    rows=_rows,
)
