"""``python evaluate.py report=closed_loop``: drivers from the same starts, in the reactive
synthetic world (``report.world=synthetic``) or on the logged scenes of a prepared folder
(``report.world=logs``, the windows of ``data``'s ``report.split``); the metrics as means
with 95 % intervals (scenarios resampled) and a GIF of the first start beside the
reference. Writes ``<out>/closed_loop.md`` (``closed_loop_logs.md``) and the GIFs.

Every window driver builds its windows with the settings of ``data``'s cache (its
``layout.json``): the cache the learned cost and the networks were trained on.

Drivers, in both worlds (:mod:`cpbp.closed_loop.roster`): the planner with the learned cost
(``report.weights``) and the oracle (the world's rollouts, or the logged futures), CTRV, or
the CMP checkpoints of ``report.networks`` (a conditional and a non-conditional one) as
predictions; every ranker of ``report.rankers`` with the oracle, fitted on the IRL windows of
``report.fit_data``'s cache with the logged futures (as ``report=planning`` fits them); and a
driver that always brakes. The synthetic world adds its planted driver (the reference) and
the planner with the planted cost; log replay has the log as its reference.
``report.drivers`` runs only the drivers it names (the reference always runs): rows added to
a table made before, from the same starts. The starts run on the jobs' process executor
(``report.workers`` processes).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import polars as pl
from omegaconf import DictConfig, OmegaConf

from cpbp.closed_loop.drivers import Oracle, PlannerDriver
from cpbp.closed_loop.loop import LoopConfig
from cpbp.closed_loop.page import AGENTS_SAID, LOG, REFERENCE, Start, page
from cpbp.closed_loop.roster import chosen, fit_data, fitted_rankers, window_drivers
from cpbp.closed_loop.synthetic import PlantedDriver
from cpbp.planning.rankers import RANKERS
from cpbp.settings import check_common, settings_of
from cpbp.tasks import ensure_cache
from womd_tools.cache.store import Layout
from womd_tools.configs import check_ranges, typed, within
from womd_tools.errors import ConfigError, InputError
from womd_tools.synth.config import refuse_made_for
from womd_tools.synth.world import WorldConfig
from womd_tools.tables.content import read_table

WORLDS = ("synthetic", "logs")
# The planted cost scoring every proposal against the world's rollout under the one that
# carries on: what the reaction is worth when driving.
NOBODY_REACTS = "non-reactive oracle + planted cost"


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=closed_loop``'s settings (conf/report/closed_loop.yaml)."""

    world: str = "synthetic"
    weights: str | None = None
    networks: dict[str, str | None] = field(default_factory=dict)
    drivers: tuple[str, ...] | None = None
    rankers: tuple[str, ...] = RANKERS
    fit_data: Any = None  # a conf/data option's name, or a data group (given as it is)
    fit_windows: int = within(1, 1_000_000, default=400)
    duration_s: float = within(0, 60, default=8.0, low_open=True)
    replan_s: float = within(0.1, 20, default=1.0)
    workers: int = within(1, 1024, default=2)
    seed: int = within(0, 2**32 - 1, default=5)
    world_settings: WorldConfig = field(default_factory=WorldConfig)
    layouts: tuple[str, ...] = ("straight", "curved", "intersection", "merge")
    scenarios: int = within(1, 100_000, default=3)
    start_steps: tuple[int, ...] = within(0, 599, default=(19,))
    animate: tuple[str, ...] = ("intersection",)
    split: str = "test"
    max_starts: int = within(1, 1_000_000, default=200)
    agents: tuple[str, ...] = ("log", "idm")

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.world not in WORLDS:
            raise ValueError(f"world={self.world}: one of {list(WORLDS)}")
        if not self.agents or set(self.agents) - set(AGENTS_SAID):
            raise ValueError(f"agents={list(self.agents)}: some of {list(AGENTS_SAID)}")

    @property
    def loop(self) -> LoopConfig:
        return LoopConfig(duration_s=self.duration_s, replan_s=self.replan_s)


def closed_loop_report(cfg: DictConfig) -> Path:
    check_common(cfg)
    raw = cfg.report
    s = report_settings(raw)
    window = Layout.read(ensure_cache(cfg.data)).settings
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    if s.weights is None:
        raise ConfigError("report.weights: the weights.json of `train.py model=irl`")
    fit = fit_data(s.fit_data, cfg.data) if s.rankers else cfg.data
    rankers = fitted_rankers(s.rankers, fit, s.fit_windows)
    drivers: dict[str, Any] = window_drivers(s.weights, s.networks, rankers)
    if s.world == "synthetic":
        planted = s.world_settings.weight_vector / s.world_settings.temperature
        drivers = {
            REFERENCE: PlantedDriver(),
            "oracle + planted cost": PlannerDriver(planted, Oracle(), "oracle + planted cost"),
            NOBODY_REACTS: PlannerDriver(planted, Oracle(reacts=False), NOBODY_REACTS),
            **drivers,
        }
        drivers = chosen(drivers, s.drivers, REFERENCE)
        scenes: list[tuple[Any, ...]] = [
            (layout, index, step)
            for layout in s.layouts
            for index in range(s.scenarios)
            for step in s.start_steps
        ]
        drawn = [sc[0] in s.animate and sc[1] == 0 and sc[2] == s.start_steps[0] for sc in scenes]
    else:
        drivers = chosen({LOG: None, **drivers}, s.drivers, LOG)
        scenes = log_starts(Path(cfg.data.root), s.split, s.max_starts)
        drawn = [k == 0 for k in range(len(scenes))]
    starts = [
        Start(k, s, window, drivers, scene, draw)
        for k, (scene, draw) in enumerate(zip(scenes, drawn, strict=True))
    ]
    lines = page(s, starts, out, str(cfg.data.root))
    report = out / ("closed_loop.md" if s.world == "synthetic" else "closed_loop_logs.md")
    report.write_text("\n".join(lines) + "\n")
    print(f"closed-loop report: {report}")
    return report


def report_settings(raw: Any) -> Settings:
    """``report``'s typed settings, every key checked (``world_settings`` as a world)."""
    given = {
        "world_settings": synthetic_world(raw.get("world_settings")),
        "fit_data": raw.get("fit_data"),  # a name or a data group, which fit_data reads
    }
    return settings_of(Settings, raw, "report", **given)


def synthetic_world(settings: Any) -> WorldConfig:
    """The world of ``report.world_settings``: ``WorldConfig``'s own names and groups
    (``{temperature: 0.25, slow_leader_share: 1.0, rules: {closing_share: 0.4}}``), each
    checked by type and range; None, the default world. What the windows decide is not
    among them: the world is made for the cache's windows (``run_synthetic``)."""
    raw: Any = (
        OmegaConf.to_container(settings, resolve=True)
        if isinstance(settings, DictConfig)
        else settings
    ) or {}
    for key, value in raw.items() if isinstance(raw, dict) else ():
        refuse_made_for(str(key), "report.world_settings.")
        for inner in value if isinstance(value, dict) else ():
            refuse_made_for(f"{key}.{inner}", "report.world_settings.")
    return typed(WorldConfig, raw, "report.world_settings")


# --- log replay's starts -----------------------------------------------------------------


def log_starts(root: Path, split: str, max_starts: int) -> list[tuple[Any, ...]]:
    """``(source path, record index, scenario id, current step)`` of the windows of
    ``split`` in a prepared folder's windows table, in scenario and step order."""
    columns = ["source_path", "source_record", "scenario_id", "current_step", "split"]
    try:
        table = pl.from_arrow(read_table(root, "windows").select(columns))
    except (OSError, ValueError, KeyError) as err:
        raise InputError(f"{root}: no readable windows table ({err}); prepare it first") from err
    assert isinstance(table, pl.DataFrame)
    windows = table.filter(pl.col("split") == split).sort("scenario_id", "current_step")
    if windows.height == 0:
        found = sorted(table.get_column("split").unique().to_list())
        raise InputError(f"{root}: no windows in split {split!r} (it has {found}); report.split=")
    rows = windows.head(max_starts).select(columns[:4]).rows()
    return [(str(p), int(i), str(s), int(t)) for p, i, s, t in rows]
