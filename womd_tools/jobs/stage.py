"""The stage registry: every stage declares, once, its name, upstream stages, what its
output's config hash covers, and how it runs.

Two kinds of stage:

- *scenario stages* (``rows`` and ``schema`` set) read TFRecords; all of them chosen for a
  job run in one pass per shard (``jobs/shard.py``), each turning every scenario's windows
  into rows of its table ``<out>/<name>/split=<split>/<shard>.parquet``;
- *folder stages* (``run`` set) read earlier stages' outputs and report a summary. One
  that works shard by shard may also set ``follow_on``: the scenario pass then runs it for
  each shard it has just made, in the same worker (no waiting for the slowest shard of
  the pass), and ``run`` does only what is left. With ``row_sink`` too, a pass that makes
  all its upstream tables hands it every scenario's rows as they are made, and its
  follow-on works from those instead of reading the tables back.

Each stage is one module of :mod:`womd_tools.jobs.stages` that defines ``STAGE``; the
registry finds them and orders them by their upstream stages. :func:`config_hash` covers
the windows settings, the split, the layout and the schema version for every stage, plus
the settings groups ``hash_settings`` names and the constants ``hash_extra`` holds.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import pkgutil
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field
from functools import cache
from typing import TYPE_CHECKING, Any, Protocol

from womd_tools.errors import ConfigError
from womd_tools.jobs.config import PrepSettings
from womd_tools.tables.schemas import SCHEMA_VERSION


class RowSink(Protocol):
    """What a stage's ``row_sink`` makes for one shard: it gathers the scenario pass's rows
    for the stage's follow-on, which completes it, or is dropped with :meth:`abort`."""

    def add(self, split: str, rows: Mapping[str, pa.Table]) -> None: ...

    def abort(self) -> None: ...


if TYPE_CHECKING:
    import pyarrow as pa

    from womd_tools.jobs.manifest import ShardEntry
    from womd_tools.jobs.summary import StageSummary
    from womd_tools.scenario.types import Scenario
    from womd_tools.windows.extract import Windows

    RowsFn = Callable[[Scenario, Windows, PrepSettings, str, int], pa.Table]
    # (settings, input files, lease, the entries the scenario pass made already by shard)
    RunFn = Callable[[PrepSettings, list[str], str | None, Mapping[str, ShardEntry]], StageSummary]
    # shard, lease, what its row sink gathered in the pass (or None)
    FollowOnFn = Callable[[PrepSettings, str, str | None, RowSink | None], ShardEntry | None]
    # shard, the pass's table schemas by stage
    RowSinkFn = Callable[[PrepSettings, str, Mapping[str, pa.Schema]], RowSink]


@dataclass(frozen=True)
class Stage:
    name: str
    upstream: tuple[str, ...] = ()
    hash_settings: tuple[str, ...] = ()  # PrepSettings groups the output depends on
    hash_extra: Mapping[str, str] = field(default_factory=dict)  # bumped on format changes
    schema: Callable[[PrepSettings], pa.Schema] | None = None
    rows: RowsFn | None = None  # (scenario, windows, settings, source path, record index)
    run: RunFn | None = None
    follow_on: FollowOnFn | None = None  # settings, shard, lease: its entry, None if up to date
    row_sink: RowSinkFn | None = None  # gathers the pass's rows for ``follow_on``

    def __post_init__(self) -> None:
        if (self.rows is None) == (self.run is None) or (self.rows is None) != (
            self.schema is None
        ):
            raise ValueError(f"stage {self.name}: give rows and schema, or run")

    @property
    def reads_scenarios(self) -> bool:
        return self.rows is not None


@cache
def registry() -> dict[str, Stage]:
    """Every stage, in data-flow order (upstream first, then by name)."""
    import womd_tools.jobs.stages as package

    found: dict[str, Stage] = {}
    for info in pkgutil.iter_modules(package.__path__):
        module: Any = importlib.import_module(f"{package.__name__}.{info.name}")
        stage: Stage = module.STAGE
        found[stage.name] = stage
    ordered: dict[str, Stage] = {}
    while len(ordered) < len(found):
        ready = sorted(
            name
            for name, stage in found.items()
            if name not in ordered and all(u in ordered for u in stage.upstream)
        )
        if not ready:
            missing = sorted(set(found) - set(ordered))
            raise ValueError(f"stages {missing}: upstream stages missing or in a cycle")
        ordered[ready[0]] = found[ready[0]]
    return ordered


def check_stages(names: tuple[str, ...]) -> None:
    known = tuple(registry())
    if unknown := [s for s in names if s not in known]:
        raise ConfigError(f"stage {unknown[0]!r} is not one of {known}")


def config_hash(settings: PrepSettings, stage: str) -> str:
    """What the stage's output content depends on; not where it runs or how it is shown."""
    declared = registry()[stage]
    relevant: dict[str, object] = {
        "stage": stage,
        "schema_version": SCHEMA_VERSION,
        "layout": settings.layout,
        "windows": asdict(settings.windows),
        "split": settings.split_fractions,
    }
    relevant |= {key: asdict(getattr(settings, key)) for key in declared.hash_settings}
    relevant |= declared.hash_extra
    text = json.dumps(relevant, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
