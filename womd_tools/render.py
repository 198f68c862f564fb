"""Pictures of a window: the map, agents as boxes with heading, history and future, every
agent's routes, and the AV reference route (matplotlib, no screen needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

from womd_tools.geometry import box_corners
from womd_tools.maps.context import MapContext
from womd_tools.scenario.enums import ObjectType
from womd_tools.scenario.types import Scenario
from womd_tools.windows.extract import Windows

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Polygon

TYPE_COLOURS = {
    ObjectType.VEHICLE: "#3b6ea8",
    ObjectType.PEDESTRIAN: "#c0504d",
    ObjectType.CYCLIST: "#9bbb59",
    ObjectType.OTHER: "#7f7f7f",
}


def render_window(
    scenario: Scenario,
    windows: Windows,
    context: MapContext,
    k: int,
    path: Path,
    *,
    view_m: float = 70.0,
) -> None:
    """Draws window ``k`` around the AV into ``path`` (PNG): the map, every agent's routes,
    history, logged future and box, and the AV reference route."""
    fig, ax = plt.subplots(figsize=(9, 9))
    _draw_map(ax, scenario)
    for slot in np.flatnonzero(windows.slot_valid[k]).tolist():
        _draw_agent(ax, windows, context, k, slot)
    ref = int(context.av_reference_route[k])
    if ref >= 0:
        ok = context.waypoints["valid"][k, 0, ref]
        ax.plot(
            context.waypoints["x"][k, 0, ref][ok],
            context.waypoints["y"][k, 0, ref][ok],
            color="#f28e2b",
            lw=3.5,
            alpha=0.8,
            zorder=4,
            label="AV reference route",
        )
    ax_x, ax_y = windows.av_pose[k, :2]
    ax.set_xlim(ax_x - view_m, ax_x + view_m)
    ax.set_ylim(ax_y - view_m, ax_y + view_m)
    ax.set_aspect("equal")
    ax.set_title(
        f"scenario {scenario.scenario_id}, window {int(windows.window_index[k])} "
        f"(t = {int(windows.current_step[k])})",
        fontsize=9,
    )
    _legend(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_map(ax: Any, scenario: Scenario) -> None:
    m = scenario.map
    for line in m.lanes.polylines:
        ax.plot(line[:, 0], line[:, 1], color="#d0d0d0", lw=0.8, zorder=1)
    for line in m.road_lines.points:
        ax.plot(line[:, 0], line[:, 1], color="#a0a0a0", lw=0.8, ls="--", zorder=1)
    for line in m.road_edges.points:
        ax.plot(line[:, 0], line[:, 1], color="#303030", lw=1.2, zorder=1)
    for polygon in m.crosswalks.points:
        ax.add_patch(
            Polygon(polygon[:, :2], closed=True, fc="#f3e7b5", ec="#c8a93c", hatch="//", zorder=2)
        )


def _draw_agent(ax: Any, windows: Windows, context: MapContext, k: int, slot: int) -> None:
    """One agent of window ``k``: its routes (one colour per agent), history, logged future,
    box and heading arrow."""
    colour = TYPE_COLOURS.get(ObjectType(int(windows.types[k, slot])), "#7f7f7f")
    valid = context.waypoints["valid"][k, slot]
    for j in range(int(context.route_count[k, slot])):
        rx = context.waypoints["x"][k, slot, j][valid[j]]
        ry = context.waypoints["y"][k, slot, j][valid[j]]
        ax.plot(rx, ry, color=plt.get_cmap("tab10")(slot % 10), lw=1.0, alpha=0.45, zorder=3)
    hist_ok = windows.history_valid[k, slot]
    ax.plot(
        windows.history["x"][k, slot][hist_ok],
        windows.history["y"][k, slot][hist_ok],
        color=colour,
        lw=2.0,
        zorder=5,
    )
    fut_ok = windows.future_valid[k, slot]
    ax.plot(
        windows.future["x"][k, slot][fut_ok],
        windows.future["y"][k, slot][fut_ok],
        color=colour,
        lw=1.5,
        ls=":",
        zorder=5,
    )
    x, y = windows.history["x"][k, slot, -1], windows.history["y"][k, slot, -1]
    heading = float(windows.history["heading"][k, slot, -1])
    length, width = (max(float(v), 0.5) for v in windows.size[k, slot, :2])
    face = "#f28e2b" if slot == 0 else colour
    ax.add_patch(
        Polygon(
            box_corners(np.array([x, y]), np.asarray(heading), np.array([length, width])),
            closed=True,
            fc=face,
            ec="black",
            lw=0.8,
            zorder=6,
        )
    )
    ax.annotate(
        "",
        (x + np.cos(heading) * length * 0.8, y + np.sin(heading) * length * 0.8),
        (x, y),
        arrowprops={"arrowstyle": "->", "lw": 1.0},
        zorder=7,
    )


def _legend(ax: Any) -> None:
    """Legend entries for what the colours mean, drawn as empty artists."""
    ax.plot([], [], color="black", lw=2.0, label="history")
    ax.plot([], [], color="black", lw=1.5, ls=":", label="future (logged)")
    ax.plot([], [], color="grey", lw=1.0, alpha=0.6, label="routes (one colour per agent)")
    for kind, colour in (
        ("AV", "#f28e2b"),
        *((t.name.lower(), c) for t, c in TYPE_COLOURS.items()),
    ):
        ax.add_patch(Polygon(np.zeros((3, 2)), fc=colour, ec="black", lw=0.8, label=kind))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=8)
