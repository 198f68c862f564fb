"""The planning explorer: one planning step of one cached window as a self-contained HTML
page (Bokeh inline; opens from disk).

``python evaluate.py report=explore report.weights=outputs/train/demo_irl/weights.json
report.prediction=cmp report.checkpoint=outputs/train/demo/checkpoints/last.ckpt``

Shown in the AV frame: the routes, the agents' histories, every proposal coloured by its
max-ent probability (the chosen one thick, the logged human future dashed); a slider over
the proposals, most probable first, draws the predictions of the other agents under the
one it picks (every mode, dashed by mode probability); and a table of every proposal's cost
broken down as feature x weight, which sum to the cost that gives the probability.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig

from cpbp.data.cache import CacheSplit
from cpbp.parts import group_option
from cpbp.planning.planner import Plan, Planner
from cpbp.planning.rankers import load_weights
from cpbp.settings import check_common, settings_of
from cpbp.tasks import ensure_cache
from womd_tools.behaviour.features import feature_names
from womd_tools.behaviour.frenet import Lateral
from womd_tools.configs import check_ranges, within
from womd_tools.errors import ConfigError
from womd_tools.explore import AV_COLOUR, html_document, selector


def cost_table(plan: Plan, weights: np.ndarray, order: list[int]) -> dict[str, list[Any]]:
    """The rows of the page's table, proposals in ``order``: probability, target speed,
    lane, and the cost as one ``feature x weight`` column per feature, which sum to it."""
    contributions = plan.features * weights  # (M, 7)
    p = plan.probabilities
    table: dict[str, list[Any]] = {
        "rank": list(range(1, len(order) + 1)),
        "proposal": order,
        "probability": [float(p[m]) for m in order],
        "target_speed": [float(plan.proposals.target_speed[0, m]) for m in order],
        "lateral": [Lateral(int(plan.proposals.lateral[m])).name.lower() for m in order],
        "cost": [float(contributions[m].sum()) for m in order],
    }
    for i, name in enumerate(feature_names()):
        table[name] = [float(contributions[m, i]) for m in order]
    return table


def proposal_order(plan: Plan) -> list[int]:
    """The valid proposals, most probable first."""
    ok = plan.proposals.valid[0]
    return [int(m) for m in np.argsort(-plan.probabilities, kind="stable") if ok[m]]


def planning_page(window: dict[str, Any], plan: Plan, weights: np.ndarray, title: str) -> str:
    """The page of one planned window (a batch of one, AV frame)."""
    from bokeh.layouts import column, row
    from bokeh.models import ColumnDataSource, CustomJS, LinearColorMapper, Range1d
    from bokeh.models.annotations import ColorBar
    from bokeh.models.widgets import DataTable, Div, NumberFormatter, TableColumn
    from bokeh.palettes import Viridis256
    from bokeh.plotting import figure

    p = plan.probabilities
    order = proposal_order(plan)
    xy = plan.proposals.xy[0]
    plot = figure(
        width=820,
        height=620,
        match_aspect=True,
        x_range=Range1d(start=-30, end=90),
        y_range=Range1d(start=-45, end=45),
        title=title,
        tools="pan,wheel_zoom,box_zoom,reset,save",
    )
    routes, valid = window["routes"][0].float().numpy(), window["routes_valid"][0].numpy()
    route_lines = [
        (routes[s, r, valid[s, r], 0].tolist(), routes[s, r, valid[s, r], 1].tolist())
        for s in range(routes.shape[0])
        for r in range(routes.shape[1])
        if valid[s, r].any()
    ]
    plot.multi_line(
        [x for x, _ in route_lines], [y for _, y in route_lines], color="#d0d0d0", line_width=1
    )
    history = window["agent_history"][0].numpy()
    history_ok = window["agent_history_valid"][0].numpy()
    agents = [s for s in range(history.shape[0]) if history_ok[s].any()]
    plot.multi_line(
        [history[s, history_ok[s], 0].tolist() for s in agents],
        [history[s, history_ok[s], 1].tolist() for s in agents],
        color=[AV_COLOUR if s == 0 else "#3b6ea8" for s in agents],
        line_width=2.5,
    )
    plot.scatter(
        [float(history[s, history_ok[s]][-1, 0]) for s in agents],
        [float(history[s, history_ok[s]][-1, 1]) for s in agents],
        color=[AV_COLOUR if s == 0 else "#3b6ea8" for s in agents],
        size=8,
    )
    mapper = LinearColorMapper(palette=Viridis256, low=0.0, high=float(p[order].max()))
    proposals = ColumnDataSource(
        {
            "xs": [xy[m, :, 0].tolist() for m in reversed(order)],  # most probable on top
            "ys": [xy[m, :, 1].tolist() for m in reversed(order)],
            "p": [float(p[m]) for m in reversed(order)],
        }
    )
    plot.multi_line(
        "xs", "ys", source=proposals, line_color={"field": "p", "transform": mapper}, line_width=1.5
    )
    plot.add_layout(ColorBar(color_mapper=mapper, title="probability"), "right")
    future = window["plan_target"][0].numpy()
    plot.line(future[:, 0], future[:, 1], color="black", line_dash="dashed", line_width=2)
    chosen = xy[plan.choice]
    plot.line(chosen[:, 0], chosen[:, 1], color="#e15759", line_width=4, alpha=0.8)

    # predictions under each proposal: (M, K, N, T, 2) -> per proposal, one line per
    # mode and agent where the agent is valid
    predicted, modes = plan.predicted.xy[0], plan.predicted.probability[0]
    agent_ok = plan.predicted.valid[0].any(-1)
    under: list[dict[str, list[Any]]] = []
    for m in order:
        lines: dict[str, list[Any]] = {"xs": [], "ys": [], "alpha": []}
        for k in range(predicted.shape[1]):
            for n in np.flatnonzero(agent_ok):
                lines["xs"].append(np.round(predicted[m, k, n, :, 0], 2).tolist())
                lines["ys"].append(np.round(predicted[m, k, n, :, 1], 2).tolist())
                lines["alpha"].append(float(0.25 + 0.75 * modes[m, k] / max(modes[m].max(), 1e-9)))
        under.append(lines)
    shown = ColumnDataSource(under[0])
    plot.multi_line(
        "xs", "ys", source=shown, color="#59a14f", line_dash="dotted", line_width=2,
        line_alpha="alpha",
    )  # fmt: skip
    picked = ColumnDataSource({"x": xy[order[0], :, 0].tolist(), "y": xy[order[0], :, 1].tolist()})
    plot.line("x", "y", source=picked, color="#ff00aa", line_width=3)

    table = cost_table(plan, weights, order)
    rows = ColumnDataSource(table)
    number = NumberFormatter(format="0.000")
    columns = [
        TableColumn(field="rank", title="#"),
        TableColumn(field="probability", title="P", formatter=number),
        TableColumn(
            field="target_speed", title="target m/s", formatter=NumberFormatter(format="0.0")
        ),
        TableColumn(field="lateral", title="lane"),
        TableColumn(field="cost", title="cost = sum", formatter=number),
        *(
            TableColumn(field=name, title=f"{name} x w", formatter=number)
            for name in feature_names()
        ),
    ]
    grid = DataTable(source=rows, columns=columns, width=1280, height=330, index_position=None)
    labels = [
        f"#{i + 1}: proposal {m}, P = {p[m]:.3f}, {table['lateral'][i]}, "
        f"{table['target_speed'][i]:.1f} m/s"
        for i, m in enumerate(order)
    ]
    slider, chooser = selector(labels, "proposal (most probable first)")
    info = Div(text=labels[0], width=820)
    slider.js_on_change(
        "value",
        CustomJS(
            args={
                "shown": shown,
                "under": under,
                "picked": picked,
                "paths": [{"x": xy[m, :, 0].tolist(), "y": xy[m, :, 1].tolist()} for m in order],
                "info": info,
                "labels": labels,
                "chooser": chooser,
                "rows": rows,
            },
            code=SHOW_PROPOSAL,
        ),
    )
    rows.selected.js_on_change("indices", CustomJS(args={"slider": slider}, code=PICK_FROM_TABLE))
    weights_text = ", ".join(f"{n} {w:+.3f}" for n, w in zip(feature_names(), weights, strict=True))
    legend = Div(
        text=(
            "proposals coloured by probability; red: chosen; magenta: the proposal picked "
            "below; green dotted: the other agents predicted under it (every mode, fainter "
            f"the less probable); black dashed: the logged human future.<br>weights: {weights_text}"
        ),
        width=1280,
    )
    page = column(row(slider, chooser), info, plot, legend, grid)
    return html_document(page, title, slider)


SHOW_PROPOSAL = """
const i = cb_obj.value;
shown.data = under[i];
picked.data = paths[i];
info.text = labels[i];
if (chooser.value !== labels[i]) { chooser.value = labels[i]; }
if (rows.selected.indices[0] !== i) { rows.selected.indices = [i]; }
console.log("womd-explore: proposal " + labels[i]);
"""
PICK_FROM_TABLE = "if (cb_obj.indices.length) { slider.value = cb_obj.indices[0]; }"


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=explore``'s settings (conf/report/explore.yaml)."""

    weights: str | None = None
    prediction: str = "ctrv"
    checkpoint: str | None = None
    split: str = "test"
    window: int = within(0, 2**31 - 1, default=0)

    def __post_init__(self) -> None:
        check_ranges(self)


def explore_report(cfg: DictConfig) -> Path:
    """``report=explore``: writes ``<out>/plan_explorer.html``; returns its path."""
    check_common(cfg)
    r, out = settings_of(Settings, cfg.report, "report"), Path(cfg.out)
    if r.weights is None:
        raise ConfigError("report.weights: the weights.json of `train.py model=irl`")
    folder = ensure_cache(cfg.data)
    split = CacheSplit(folder, r.split)
    if not 0 <= r.window < len(split):
        raise ConfigError(f"report.window={r.window}: the {r.split} split has {len(split)} windows")
    extra = {} if r.checkpoint is None else {"checkpoint": r.checkpoint}
    predictor = group_option("prediction", r.prediction, **extra)
    weights = load_weights(r.weights)
    window = split.batch([r.window])
    plan = Planner(weights, predictor).plan(window)
    title = (
        f"{r.split} window {r.window}: {predictor.name} predictions, cost {Path(r.weights).name}; "
        f"chosen p = {plan.probabilities[plan.choice]:.2f}"
    )
    out.mkdir(parents=True, exist_ok=True)
    page = out / "plan_explorer.html"
    page.write_text(planning_page(window, plan, weights, title))
    print(f"planning explorer: {page}")
    return page
