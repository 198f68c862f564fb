"""The data card (markdown + PNG histograms) of an output, from its Parquet tables.

Everything is computed with polars from what the tables hold; the schema tables are
generated from the ``pyarrow`` schemas. The wording lives in ``data_cards/template.md``.
The card stage (:mod:`womd_tools.jobs.stages.card`) gathers what the job knows (settings,
the tables' committed files, the manifest's counts) into a :class:`CardInputs`.
"""

from __future__ import annotations

import json
import math
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import polars as pl
import pyarrow as pa

from womd_tools.cache.layout import ArraySpec, cache_layout
from womd_tools.cache.packing import stored_layout
from womd_tools.configs import card_template
from womd_tools.errors import InputError
from womd_tools.io.output import Output
from womd_tools.maps.context import MapConfig
from womd_tools.maps.filters import ReferenceReason
from womd_tools.maps.routes import NoRouteReason
from womd_tools.scenario.enums import ObjectType
from womd_tools.synth.files import WORLD_FILE
from womd_tools.tables.schemas import QUARANTINE_SCHEMA, maps_schema, windows_schema
from womd_tools.windows.extract import WindowConfig

matplotlib.use("Agg")
import matplotlib.pyplot as plt


@dataclass(frozen=True)
class CardInputs:
    """What a card is written from."""

    dataset: str
    card_dir: str  # a local folder or a bucket prefix
    out: str
    inputs: tuple[str, ...]
    windows: WindowConfig
    maps: MapConfig
    tables: Output  # where the windows and maps tables are
    files: dict[str, list[str]]  # the committed files of the windows and maps tables
    hashes: dict[str, str]  # config hash by stage
    shards: int
    records: int
    bad_records: int
    code_version: str


def _scan(card: CardInputs, table: str) -> pl.LazyFrame:
    files = card.files[table]
    if not files:
        raise InputError(f"{card.tables}: no finished {table} shards; run stage={table} first")
    return pl.scan_parquet(files, hive_partitioning=True)


def _markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)


def schema_markdown(name: str, schema: pa.Schema) -> str:
    rows = [(f"`{f.name}`", f"`{f.type}`", "yes" if f.nullable else "no") for f in schema]
    return f"### `{name}`\n\n" + _markdown_table(["column", "type", "nullable"], rows)


def _note(spec: ArraySpec) -> str:
    notes = [spec.doc] if spec.doc else []
    if spec.per != "window":
        notes.append(f"one row per {spec.per}")
    return "; ".join(notes)


def cache_layout_markdown(specs: list[ArraySpec]) -> str:
    """The cache arrays (or files) as a table: name, shape per row, dtype, channels."""
    rows = [
        (
            f"`{spec.name}`",
            "(" + ", ".join(str(n) for n in spec.shape) + ")",
            f"`{spec.dtype}`",
            ", ".join(spec.channels),
            _note(spec),
        )
        for spec in specs
    ]
    header = ["array", "shape", "dtype", "channels", "note"]
    return _markdown_table(header, rows)


def _bar(
    path: Path, labels: Sequence[str], values: Sequence[float], title: str, ylabel: str
) -> None:
    fig, ax = plt.subplots(figsize=(5, 3.2))
    # at positions, labelled: labels that read as numbers ("0", "1") on a categorical axis
    # make matplotlib log a line per chart that nobody can act on
    positions = list(range(len(labels)))
    ax.bar(positions, values, color="#3b6ea8")
    ax.set_xticks(positions, list(labels))
    ax.set_title(title)
    ax.set_ylabel(ylabel)
    for i, v in enumerate(values):
        ax.annotate(f"{v:g}", (i, v), ha="center", va="bottom", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _histogram(path: Path, values: list[float], title: str, xlabel: str) -> None:
    fig, ax = plt.subplots(figsize=(5, 3.2))
    finite = [v for v in values if v is not None and math.isfinite(v)]
    ax.hist(finite, bins=30, color="#3b6ea8")
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("windows")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_card(settings: CardInputs) -> str:
    """Writes ``<card_dir>/<dataset>.md`` and its PNGs (in ``<card_dir>/<dataset>/``), a
    local folder or a bucket prefix; returns the markdown's name."""
    target = Output.of(settings.card_dir)
    windows, maps = _card_tables(settings)
    funnel = _funnel(maps, settings)
    fields = _fields(settings, windows, funnel) | _agent_tables(settings)
    fields["routes_same_road"] = int(
        maps.select(pl.col("routes_same_road").arr.explode().cast(pl.Int64).sum()).item()
    )
    text = card_template().read_text().format(**fields)
    with tempfile.TemporaryDirectory(prefix="womd-card-") as scratch:
        folder = target.local or Path(scratch)
        (folder / settings.dataset).mkdir(parents=True, exist_ok=True)
        _draw(folder / settings.dataset, windows, maps, funnel)
        if target.local is None:  # matplotlib writes files; a bucket takes them whole
            for png in sorted((folder / settings.dataset).glob("*.png")):
                target.write_bytes(f"{settings.dataset}/{png.name}", png.read_bytes())
    card = f"{settings.dataset}.md"
    target.write_bytes(card, text.encode())
    return target.uri(card)


def _card_tables(out: CardInputs) -> tuple[pl.DataFrame, pl.DataFrame]:
    """The columns of the windows and maps tables the card reads."""
    windows = (
        _scan(out, "windows")
        .select(
            "split",
            "scenario_id",
            "av_mean_speed_mps",
            "num_vehicles",
            "num_pedestrians",
            "num_cyclists",
        )
        .collect()
    )
    maps = (
        _scan(out, "maps")
        .select(
            "av_mean_speed_mps",
            "av_reference_route",
            "lane_change_possible",
            "irl_eligible",
            "can_change_left",
            "can_change_right",
            "route_count",
            "routes_same_road",
            "no_route_reason",
        )
        .collect()
    )
    return windows, maps


def _funnel(maps: pl.DataFrame, settings: CardInputs) -> list[tuple[str, int]]:
    """The IRL filter's steps, in the order ``maps/filters.py`` applies them, and the
    windows left after each."""
    m = settings.maps
    referenced = maps.filter(pl.col("av_reference_route") >= 0)
    fast = referenced.filter(pl.col("av_mean_speed_mps") >= m.irl_min_speed_mps)
    return [
        ("windows in", maps.height),
        ("AV reference route, its future within the routes' lanes", referenced.height),
        (f"AV mean speed ≥ {m.irl_min_speed_mps} m/s", fast.height),
        ("lane change possible or sampled (irl_eligible)", int(maps["irl_eligible"].sum())),
    ]


def _agent_tables(out: CardInputs) -> dict[str, str]:
    """Per agent type: why agents have no routes and which plausibility bounds they break;
    per window: why the AV has no reference route."""
    keys = ["scenario_id", "window_index"]
    agents = (
        _scan(out, "windows")
        .select(*keys, "agent_type", "agent_valid", "agent_implausible")
        .join(_scan(out, "maps").select(*keys, "no_route_reason", "av_reference_reason"), on=keys)
        .collect()
    )
    slots = (
        agents.select(
            pl.col("agent_type").arr.explode(),
            pl.col("agent_valid").arr.explode(),
            pl.col("agent_implausible").arr.explode(),
            pl.col("no_route_reason").arr.explode(),
        )
        .filter(pl.col("agent_valid"))
        .with_columns(pl.col("agent_type").replace_strict(_TYPE_NAMES, default="other"))
    )
    reasons = (
        slots.group_by("agent_type", "no_route_reason").len().sort("agent_type", "no_route_reason")
    )
    route_rows = [
        (t, NoRouteReason(r).name.lower().replace("_", " "), n) for t, r, n in reasons.iter_rows()
    ]
    flag_rows = []
    for name, bit in (("speed", 1), ("position jump", 2), ("acceleration (1 s)", 4)):
        flagged = slots.filter((pl.col("agent_implausible") & bit) > 0).group_by("agent_type").len()
        flag_rows += [(t, name, n) for t, n in flagged.sort("agent_type").iter_rows()]
    reference = agents.group_by("av_reference_reason").len().sort("av_reference_reason")
    reference_rows = [
        (ReferenceReason(r).name.lower().replace("_", " "), n) for r, n in reference.iter_rows()
    ]
    return {
        "route_reasons_table": _markdown_table(["agent type", "routes", "agents"], route_rows),
        "implausible_table": _markdown_table(["agent type", "bound broken", "agents"], flag_rows)
        if flag_rows
        else "No agent breaks a bound.",
        "reference_table": _markdown_table(["AV reference route", "windows"], reference_rows),
    }


_TYPE_NAMES = {int(t): t.name.lower() for t in ObjectType}


def _draw(
    folder: Path, windows: pl.DataFrame, maps: pl.DataFrame, funnel: list[tuple[str, int]]
) -> None:
    """The card's PNGs: the funnel, AV speeds, agents by type, routes per agent, lane changes."""
    _bar(
        folder / "funnel.png",
        ["in", "reference", "speed", "irl"],
        [n for _, n in funnel],
        "IRL filter funnel",
        "windows",
    )
    _histogram(
        folder / "av_speed.png",
        windows.get_column("av_mean_speed_mps").to_list(),
        "AV mean speed (future)",
        "m/s",
    )
    _bar(
        folder / "agents_by_type.png",
        ["vehicle", "pedestrian", "cyclist"],
        [
            int(windows.get_column(f"num_{t}").sum())
            for t in ("vehicles", "pedestrians", "cyclists")
        ],
        "agents by type (AV excluded)",
        "agents in windows",
    )
    counts = maps.select(
        pl.col("route_count").arr.explode(), pl.col("no_route_reason").arr.explode()
    ).filter(pl.col("no_route_reason") != NoRouteReason.PADDING)
    per_agent = counts.group_by("route_count").len().sort("route_count")
    _bar(
        folder / "routes_per_agent.png",
        [str(v) for v in per_agent.get_column("route_count")],
        per_agent.get_column("len").to_list(),
        "routes per agent",
        "agents",
    )
    left, right = maps.get_column("can_change_left"), maps.get_column("can_change_right")
    options = [
        int((~left & ~right).sum()),
        int((left & ~right).sum()),
        int((~left & right).sum()),
        int((left & right).sum()),
    ]
    _bar(
        folder / "lane_change.png",
        ["none", "left", "right", "both"],
        options,
        "AV lane-change availability",
        "windows",
    )


def _world_section(inputs: tuple[str, ...]) -> str:
    """What a synthetic input world is (its ``world.json``): the planted cost, the choice
    rule and what its AV observes; empty for WOMD inputs."""
    for given in inputs:
        path = Path(given) / WORLD_FILE
        if "://" in given or not path.is_file():
            continue
        world = json.loads(path.read_text())
        settings = world["settings"]["world"]
        weights = ", ".join(f"{k} {v:g}" for k, v in world["planted_weights"].items())
        return "\n".join(
            [
                "",
                "## The synthetic world",
                "",
                f"`{given}` was made by `womd-prep synth` (format version "
                f"{world['format_version']}, seed {world['settings']['seed']}): its AV draws "
                "its behaviour from a planted cost, the truth `evaluate.py report=recovery` "
                "checks the learned cost against.",
                "",
                f"- **Planted weights**: {weights}.",
                f"- **Choice rule**: {world['choice_rule']}; temperature "
                f"{settings['temperature']:g}.",
                f"- **When it decides**: at step 0, at step {settings['first_decision_step']}, "
                f"then every {settings['replan_s']:g} s, committing to its draw; every "
                f"{settings['safety_check_s']:g} s it redraws if its plan would collide. "
                "`av_decisions.parquet` beside `world.json` lists every decision.",
                f"- **What it observes**: {world['observation']}.",
                f"- **Counterfactuals**: at each decision window the observed agents' futures "
                f"under the chosen and {settings.get('counterfactuals', 0)} other proposals "
                "(`counterfactuals.parquet`); `womd-prep interaction` says how much the "
                "agents react to the AV's plan.",
                "",
            ]
        )
    return ""


def _fields(
    settings: CardInputs, windows: pl.DataFrame, funnel: list[tuple[str, int]]
) -> dict[str, object]:
    """What ``data_cards/template.md`` is filled with."""
    w, m = settings.windows, settings.maps
    arrays = cache_layout(w, m)
    packed_files = [f for f in stored_layout(w, m) if f.name not in {a.name for a in arrays}]
    split_rows = "\n".join(
        f"| windows in `{r['split']}` ({r['scenarios']} scenarios) | {r['windows']} |"
        for r in windows.group_by("split")
        .agg(pl.len().alias("windows"), pl.col("scenario_id").n_unique().alias("scenarios"))
        .sort("split")
        .iter_rows(named=True)
    )
    funnel_table = "| step | windows | dropped |\n|---|---:|---:|\n" + "\n".join(
        f"| {name} | {n} | {(funnel[i - 1][1] - n) if i else 0} |"
        for i, (name, n) in enumerate(funnel)
    )
    routes = m.routes
    return {
        "dataset": settings.dataset,
        "out": settings.out,
        "code_version": settings.code_version,
        "windows_hash": settings.hashes["windows"],
        "maps_hash": settings.hashes["maps"],
        "num_shards": settings.shards,
        "records": settings.records,
        "bad_records": settings.bad_records,
        "split_rows": split_rows,
        "source_world": _world_section(settings.inputs),
        "history_steps": w.history_steps,
        "future_steps": w.future_steps,
        "stride": w.stride,
        "num_agents": w.num_agents,
        "agent_types": ", ".join(t.name.lower() for t in w.agent_types),
        "max_distance_m": w.max_distance_m,
        "vehicle_distance_m": routes.vehicle_distance_m,
        "cyclist_distance_m": routes.cyclist_distance_m,
        "heading_tolerance_deg": math.degrees(routes.heading_tolerance_rad),
        "max_routes": routes.max_routes,
        "length_m": routes.length_m,
        "spacing_m": routes.spacing_m,
        "max_crosswalks": m.max_crosswalks,
        "crosswalk_distance_m": m.crosswalk_distance_m,
        "lane_change_horizon_m": m.lane_change_horizon_m,
        "irl_min_speed_mps": m.irl_min_speed_mps,
        "lane_half_width_m": m.lane_half_width_m,
        "keep_share_pct": 100 * m.irl_keep_no_lane_change_share,
        "funnel_table": funnel_table,
        "cache_layout": cache_layout_markdown(arrays),
        "cache_files": cache_layout_markdown(packed_files),
        "schemas": "\n\n".join(
            [
                schema_markdown("windows", windows_schema(w)),
                schema_markdown("maps", maps_schema(w, m)),
                schema_markdown("quarantine", QUARANTINE_SCHEMA),
            ]
        ),
    }
