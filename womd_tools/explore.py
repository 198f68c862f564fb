"""The explorer: one self-contained HTML page (Bokeh, its JavaScript inline; opens from
disk, no server) to page through a prepared output's windows.

Per window, in the scenario's frame around the AV: every agent's routes (the AV's
reference route thick), the crosswalks near it, the agents as boxes at the current step
with their 2 s history and (dashed) 5 s future, and the window's filters (speed, lane
change, IRL eligibility, why the AV has no reference route). Every window's glyphs are
in the page; a slider or a list picks which one is shown (a filter on each source, set in
the browser), so paging needs no Python.

Read from the committed files of the ``windows`` and ``maps`` tables (local or a bucket).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from womd_tools.cache.build import column
from womd_tools.errors import InputError
from womd_tools.io.output import Output
from womd_tools.jobs.manifest import committed_outputs
from womd_tools.maps.filters import ReferenceReason
from womd_tools.scenario.enums import ObjectType
from womd_tools.tables.content import read_table

AV_COLOUR = "#f28e2b"
TYPE_COLOURS = {
    ObjectType.VEHICLE: "#3b6ea8",
    ObjectType.PEDESTRIAN: "#59a14f",
    ObjectType.CYCLIST: "#b07aa1",
}
OTHER_COLOUR = "#8c8c8c"
VIEW_M = 60.0  # half the side of the view around the AV
ROUTE_STRIDE = 2  # every second route waypoint (1 m apart): the page stays a few MB


def _table(output: Output, name: str, split: str | None) -> pa.Table:
    files = committed_outputs(output, name, split)
    if not files:
        where = f" in split {split}" if split else ""
        raise InputError(f"{output}: no finished {name} shards{where}; run stage={name} first")
    return read_table(output, name, files)


def _chosen_rows(windows: pa.Table, window: tuple[str, int] | None, max_windows: int) -> list[int]:
    order = pc.sort_indices(
        windows, sort_keys=[("scenario_id", "ascending"), ("window_index", "ascending")]
    ).to_pylist()
    rows: list[int] = order[:max_windows]
    if window is not None:
        ids = windows.column("scenario_id").to_pylist()
        index = windows.column("window_index").to_pylist()
        found = [r for r in order if (ids[r], index[r]) == window]
        if not found:
            raise InputError(f"window={window[0]}:{window[1]}: no such window in the tables")
        rows = [found[0], *[r for r in rows if r != found[0]]][:max_windows]
    return rows


@dataclass
class _Layers:
    """Column data of every glyph layer, all windows together, keyed by a ``window``
    column that the page's filters select on."""

    routes: dict[str, list[Any]]
    reference: dict[str, list[Any]]
    crosswalks: dict[str, list[Any]]
    history: dict[str, list[Any]]
    future: dict[str, list[Any]]
    boxes: dict[str, list[Any]]

    @classmethod
    def empty(cls) -> _Layers:
        line = ["window", "xs", "ys", "colour"]
        return cls(
            routes={k: [] for k in line},
            reference={k: [] for k in line},
            crosswalks={k: [] for k in line},
            history={k: [] for k in line},
            future={k: [] for k in line},
            boxes={
                k: [] for k in ("window", "x", "y", "length", "width", "angle", "colour", "label")
            },
        )


def _line(
    layer: dict[str, list[Any]], window: str, x: np.ndarray, y: np.ndarray, colour: str
) -> None:
    layer["window"].append(window)
    layer["xs"].append(np.round(x, 2).tolist())
    layer["ys"].append(np.round(y, 2).tolist())
    layer["colour"].append(colour)


def explorer_data(
    output: Output,
    *,
    split: str | None = None,
    window: tuple[str, int] | None = None,
    max_windows: int = 50,
) -> tuple[_Layers, list[str], list[str], list[tuple[float, float]]]:
    """The layers, each window's label, its filters as HTML and its view centre."""
    windows = _table(output, "windows", split)
    maps = _table(output, "maps", split)
    rows = _chosen_rows(windows, window, max_windows)
    windows = windows.take(rows)
    keys = list(
        zip(windows["scenario_id"].to_pylist(), windows["window_index"].to_pylist(), strict=True)
    )
    maps_keys = list(
        zip(maps["scenario_id"].to_pylist(), maps["window_index"].to_pylist(), strict=True)
    )
    position = {key: i for i, key in enumerate(maps_keys)}
    if missing := [k for k in keys if k not in position]:
        raise InputError(f"{output}: window {missing[0]} has no maps row; rerun stage=maps")
    maps = maps.take([position[k] for k in keys])

    agent_type, agent_valid = column(windows, "agent_type"), column(windows, "agent_valid")
    length, width = column(windows, "agent_length"), column(windows, "agent_width")
    hx, hy, hv = (column(windows, f"history_{c}") for c in ("x", "y", "valid"))
    hh = column(windows, "history_heading")
    fx, fy, fv = (column(windows, f"future_{c}") for c in ("x", "y", "valid"))
    rx, ry, rv = (column(maps, f"route_{c}") for c in ("x", "y", "valid"))
    cx, cy = column(maps, "crosswalk_x"), column(maps, "crosswalk_y")
    crosswalk_count = column(maps, "crosswalk_count")
    reference = maps["av_reference_route"].to_pylist()
    reasons = maps["av_reference_reason"].to_pylist() if "av_reference_reason" in maps else None
    flags = {
        name: maps[name].to_pylist()
        for name in ("irl_eligible", "lane_change_possible", "can_change_left", "can_change_right")
    }
    speed = windows["av_mean_speed_mps"].to_pylist()
    splits = windows["split"].to_pylist() if "split" in windows.column_names else [""] * len(keys)

    layers = _Layers.empty()
    labels, infos, centres = [], [], []
    for w, (scenario_id, index) in enumerate(keys):
        tag = str(w)
        labels.append(f"{scenario_id}:{index}")
        centres.append((float(hx[w, 0, -1]), float(hy[w, 0, -1])))
        for slot in range(agent_type.shape[1]):
            if not agent_valid[w, slot]:
                continue
            colour = (
                AV_COLOUR
                if slot == 0
                else TYPE_COLOURS.get(ObjectType(int(agent_type[w, slot])), OTHER_COLOUR)
            )
            for r in range(rx.shape[2]):
                ok = rv[w, slot, r]
                if ok.any():
                    keep = np.flatnonzero(ok)[::ROUTE_STRIDE]
                    layer = layers.reference if slot == 0 and r == reference[w] else layers.routes
                    _line(layer, tag, rx[w, slot, r, keep], ry[w, slot, r, keep], colour)
            for c in range(int(crosswalk_count[w, slot])):
                _line(layers.crosswalks, tag, cx[w, slot, c], cy[w, slot, c], "#c9a227")
            ok = hv[w, slot]
            if ok.any():
                _line(layers.history, tag, hx[w, slot, ok], hy[w, slot, ok], colour)
                last = np.flatnonzero(ok)[-1]
                boxes = layers.boxes
                boxes["window"].append(tag)
                boxes["x"].append(round(float(hx[w, slot, last]), 2))
                boxes["y"].append(round(float(hy[w, slot, last]), 2))
                boxes["length"].append(float(length[w, slot]))
                boxes["width"].append(float(width[w, slot]))
                boxes["angle"].append(float(hh[w, slot, last]))
                boxes["colour"].append(colour)
                boxes["label"].append("AV" if slot == 0 else f"slot {slot}")
            ok = fv[w, slot]
            if ok.any():
                _line(layers.future, tag, fx[w, slot, ok], fy[w, slot, ok], colour)
        reason = "" if reasons is None else ReferenceReason(int(reasons[w])).name.lower()
        infos.append(
            "<b>{label}</b> (split {split})<br>AV mean speed {speed:.1f} m/s; reference route "
            "{ref}{reason}<br>IRL eligible: {irl}; lane change possible: {lc} (left {left}, "
            "right {right})".format(
                label=labels[-1],
                split=splits[w],
                speed=speed[w] if speed[w] is not None else float("nan"),
                ref=reference[w] if reference[w] >= 0 else "none",
                reason=f" ({reason})" if reason else "",
                irl=flags["irl_eligible"][w],
                lc=flags["lane_change_possible"][w],
                left=flags["can_change_left"][w],
                right=flags["can_change_right"][w],
            )
        )
    return layers, labels, infos, centres


def selector(labels: list[str], title: str) -> tuple[Any, Any]:
    """A slider and a list over ``labels``, kept in step with each other."""
    from bokeh.models import CustomJS
    from bokeh.models.widgets import Select, Slider

    slider = Slider(start=0, end=max(len(labels) - 1, 1), value=0, step=1, title=title)
    slider.disabled = len(labels) < 2
    options: list[str | tuple[Any, str]] = list(labels)
    chooser = Select(value=labels[0], options=options, title="jump to")
    chooser.js_on_change(
        "value",
        CustomJS(args={"slider": slider, "labels": labels}, code=PICK_BY_LABEL),
    )
    return slider, chooser


PICK_BY_LABEL = "slider.value = labels.indexOf(cb_obj.value);"


def explorer_page(
    output: Output,
    *,
    split: str | None = None,
    window: tuple[str, int] | None = None,
    max_windows: int = 50,
) -> str:
    """The page's HTML."""
    from bokeh.layouts import column as stack
    from bokeh.layouts import row
    from bokeh.models import CDSView, ColumnDataSource, CustomJS, GroupFilter, Range1d
    from bokeh.models.widgets import Div
    from bokeh.plotting import figure

    layers, labels, infos, centres = explorer_data(
        output, split=split, window=window, max_windows=max_windows
    )
    x0, y0 = centres[0]
    plot = figure(
        width=900,
        height=720,
        match_aspect=True,
        x_range=Range1d(start=x0 - VIEW_M, end=x0 + VIEW_M),
        y_range=Range1d(start=y0 - VIEW_M, end=y0 + VIEW_M),
        title=f"{output}: windows (scenario frame, m)",
        tools="pan,wheel_zoom,box_zoom,reset,save,hover",
        tooltips=[("agent", "@label")],
    )
    filters = []

    def view() -> CDSView:
        group = GroupFilter(column_name="window", group="0")
        filters.append(group)
        return CDSView(filter=group)

    def lines(data: dict[str, list[Any]], **style: Any) -> None:
        plot.multi_line("xs", "ys", source=ColumnDataSource(data), view=view(), **style)

    lines(layers.routes, line_color="colour", line_alpha=0.25, line_width=1)
    lines(layers.crosswalks, line_color="colour", line_width=2, line_alpha=0.8)
    lines(layers.reference, line_color="colour", line_width=5, line_alpha=0.5)
    lines(layers.history, line_color="colour", line_width=2.5)
    lines(layers.future, line_color="colour", line_width=1.5, line_dash="dashed")
    boxes = plot.rect(
        "x",
        "y",
        width="length",
        height="width",
        angle="angle",
        source=ColumnDataSource(layers.boxes),
        view=view(),
        fill_color="colour",
        fill_alpha=0.6,
        line_color="black",
    )
    plot.hover.renderers = [boxes]
    info = Div(text=infos[0], width=900)
    legend = Div(
        text=(
            f"<span style='color:{AV_COLOUR}'>&#9632; AV</span> &nbsp; "
            + " &nbsp; ".join(
                f"<span style='color:{c}'>&#9632; {t.name.lower()}</span>"
                for t, c in TYPE_COLOURS.items()
            )
            + " &nbsp; thin: routes; thick: the AV's reference route; yellow: crosswalks; "
            "solid: 2 s history; dashed: 5 s future"
        ),
        width=900,
    )
    slider, chooser = selector(labels, "window")
    slider.js_on_change(
        "value",
        CustomJS(
            args={
                "filters": filters,
                "info": info,
                "infos": infos,
                "chooser": chooser,
                "labels": labels,
                "centres": centres,
                "xr": plot.x_range,
                "yr": plot.y_range,
                "half": VIEW_M,
            },
            code=SHOW_WINDOW,
        ),
    )
    page = stack(row(slider, chooser), info, plot, legend)
    return html_document(page, f"womd-prep explore: {output}", slider)


SHOW_WINDOW = """
const w = cb_obj.value;
for (const f of filters) { f.group = String(w); }
info.text = infos[w];
if (chooser.value !== labels[w]) { chooser.value = labels[w]; }
const [x, y] = centres[w];
xr.start = x - half; xr.end = x + half; yr.start = y - half; yr.end = y + half;
console.log("womd-explore: window " + labels[w]);
"""


def html_document(layout: Any, title: str, slider: Any) -> str:
    """A whole page with BokehJS inline: it opens from disk, with no network. A link to
    ``page.html#7`` opens it with ``slider`` at 7 (a window, a proposal) to share."""
    from bokeh.document import Document
    from bokeh.embed import file_html
    from bokeh.models import CustomJS
    from bokeh.resources import INLINE

    document = Document()
    document.add_root(layout)
    document.js_on_event("document_ready", CustomJS(args={"slider": slider}, code=FROM_LINK))
    html: str = file_html(document, INLINE, title)
    return html


FROM_LINK = """
const n = parseInt(window.location.hash.slice(1), 10);
if (Number.isInteger(n) && n >= slider.start && n <= slider.end) { slider.value = n; }
"""
