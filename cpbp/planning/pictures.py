"""Scored proposals with the predictions they were scored against (like the paper's Fig. 7)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np
import torch

from cpbp.planning.planner import Plan

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib import cm


def draw_plan(
    window: dict[str, torch.Tensor],
    plan: Plan,
    predicted_xy: np.ndarray | None,
    path: Path,
    title: str = "",
) -> None:
    """AV frame: routes (grey), agents' histories, every proposal coloured by probability,
    the chosen one thick, the logged AV future dashed, and (if given) the predictions
    ``(K, N, T, 2)`` under the chosen proposal."""
    fig, ax = plt.subplots(figsize=(8, 6))
    routes, valid = window["routes"][0].float().numpy(), window["routes_valid"][0].numpy()
    for slot in range(routes.shape[0]):
        for r in range(routes.shape[1]):
            ok = valid[slot, r]
            if ok.any():
                ax.plot(routes[slot, r, ok, 0], routes[slot, r, ok, 1], color="#d8d8d8", lw=0.8)
    history = window["agent_history"][0].numpy()
    hist_ok = window["agent_history_valid"][0].numpy()
    for slot in range(history.shape[0]):
        ok = hist_ok[slot]
        if ok.any():
            colour = "#f28e2b" if slot == 0 else "#3b6ea8"
            ax.plot(history[slot, ok, 0], history[slot, ok, 1], color=colour, lw=2)
            ax.plot(*history[slot, ok][-1, :2], "o", color=colour, ms=5)
    xy, p = plan.proposals.xy[0], plan.probabilities
    colours = cm.viridis(p / max(p.max(), 1e-9))
    for m in np.argsort(p):
        if plan.proposals.valid[0, m]:
            ax.plot(xy[m, :, 0], xy[m, :, 1], color=colours[m], lw=1.0, alpha=0.8)
    ax.plot(xy[plan.choice, :, 0], xy[plan.choice, :, 1], color="#e15759", lw=3, label="chosen")
    future = window["plan_target"][0].numpy()
    ax.plot(future[:, 0], future[:, 1], "k--", lw=1.5, label="human (logged)")
    if predicted_xy is not None:
        for k in range(predicted_xy.shape[0]):
            for n in range(predicted_xy.shape[1]):
                ax.plot(
                    predicted_xy[k, n, :, 0],
                    predicted_xy[k, n, :, 1],
                    ":",
                    color="#59a14f",
                    lw=1,
                    alpha=0.7,
                    label="predicted" if k == n == 0 else None,
                )
    ax.set_aspect("equal")
    ax.set_xlim(-30, 90)
    ax.set_ylim(-40, 40)
    ax.set_xlabel("x (m, AV frame)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"proposals by probability; chosen p = {p[plan.choice]:.2f}", fontsize=9)
    ax.legend(loc="upper left", fontsize=8)
    fig.colorbar(cm.ScalarMappable(cmap="viridis"), ax=ax, label="relative probability")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
