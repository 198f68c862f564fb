"""One scene under a yielding and a passing plan, side by side (like the paper's Fig. 5/6).

For a decision window with counterfactual truth, the slowest and the fastest stored plan of
the AV: each panel draws the routes, the agents' histories, the AV's plan, every agent's
true future under that plan (dashed) and each network's most likely predicted future under
it (solid, one colour per network). A network that conditions changes its solid lines
between the panels as the dashed ones change; a non-conditional one draws the same lines
twice.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib
import numpy as np
import torch

from cpbp.data.counterfactual import Counterfactuals
from cpbp.models.cmp import CMP
from cpbp.models.reactivity import followers, most_likely

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D

BatchOf = Callable[[np.ndarray], dict[str, torch.Tensor]]  # cache rows -> their batch
COLOURS = ("#e15759", "#4e79a7", "#59a14f", "#b07aa1", "#9c755f")


def most_reactive_window(cf: Counterfactuals, batch_of: BatchOf) -> tuple[int, int, int]:
    """``(w, slow, fast)``: the decision window whose followers' true response to its
    slowest vs fastest stored plan is the largest (any agent if it has no follower), and
    those plans' indices."""
    speed = np.where(cf.plan_valid, cf.plan[:, :, -1, 3], np.nan)
    slow, fast = np.nanargmin(speed, axis=1), np.nanargmax(speed, axis=1)
    rows = np.arange(len(cf))
    gap = cf.future[rows, fast, :, -1, 0] - cf.future[rows, slow, :, -1, 0]  # (W, S)
    known = cf.future_valid[rows, fast, :, -1] & cf.future_valid[rows, slow, :, -1]
    batch = batch_of(cf.rows)
    follows = np.zeros_like(known)
    follows[:, 1:] = followers(batch)
    weight = np.where(known & follows, gap, 0.0).max(axis=1)
    weight = np.where(weight > 0, weight, np.where(known, np.abs(gap), 0.0).max(axis=1) * 1e-3)
    w = int(np.argmax(weight))
    return w, int(slow[w]), int(fast[w])


def draw_conditioning(
    networks: dict[str, CMP],
    cf: Counterfactuals,
    batch_of: BatchOf,
    path: Path,
) -> Path:
    """Draws the most reactive window under its slowest and fastest plan for ``networks``
    (label -> network); ``batch_of(rows)`` gives the cache rows' batch."""
    w, slow, fast = most_reactive_window(cf, batch_of)
    window = batch_of(cf.rows[[w]])
    history = window["agent_history"][0].numpy()
    hist_ok = window["agent_history_valid"][0].numpy()
    now = history[:, -1, :2]
    routes, route_ok = window["routes"][0].float().numpy(), window["routes_valid"][0].numpy()
    fig, axes = plt.subplots(1, 2, figsize=(13, 5.2), sharex=True, sharey=True)
    titles = ("slowest plan (yield)", "fastest plan (pass)")
    for ax, k, title in zip(axes, (slow, fast), titles, strict=True):
        for slot in range(routes.shape[0]):
            for r in range(routes.shape[1]):
                ok = route_ok[slot, r]
                if ok.any():
                    ax.plot(routes[slot, r, ok, 0], routes[slot, r, ok, 1], color="#e4e4e4", lw=0.7)
        plan = cf.plan[w, k]
        ax.plot(plan[:, 0], plan[:, 1], color="#f28e2b", lw=3, label="AV plan")
        ax.plot(plan[-1, 0], plan[-1, 1], "s", color="#f28e2b", ms=6)
        for slot in range(1, history.shape[0]):
            ok = hist_ok[slot]
            if not ok.any():
                continue
            ax.plot(history[slot, ok, 0], history[slot, ok, 1], color="#7f7f7f", lw=1.5)
            ax.plot(*now[slot], "o", color="#7f7f7f", ms=4)
            true_ok = cf.future_valid[w, k, slot]
            if true_ok.any():
                xy = cf.future[w, k, slot, true_ok]
                ax.plot(xy[:, 0], xy[:, 1], "k--", lw=1.2)
        for colour, (label, net) in zip(COLOURS, networks.items(), strict=False):
            predicted = most_likely(net)(window, cf.plan[[w], k])[0]  # (N, T, 2)
            alive = hist_ok[1:, -1]
            for n in np.flatnonzero(alive):
                xy = predicted[n] + now[n + 1]
                ax.plot(xy[:, 0], xy[:, 1], color=colour, lw=1.6, alpha=0.9, label=label)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        unique["true future"] = Line2D([], [], color="k", ls="--")
        ax.legend(unique.values(), unique.keys(), fontsize=8, loc="upper left")
        ax.set_title(f"{title}: final speed {plan[-1, 3]:.1f} m/s")
        ax.set_aspect("equal")
        ax.set_xlabel("x (m, AV frame)")
    axes[0].set_ylabel("y (m)")
    span = np.abs(np.concatenate([cf.plan[w, [slow, fast], :, :2].reshape(-1, 2), now]))
    reach = float(min(max(span.max() + 10, 30), 120))
    axes[0].set_xlim(-reach, reach)
    axes[0].set_ylim(-reach / 2.5, reach / 2.5)
    fig.suptitle("Predicted (solid, most likely mode) and true (dashed) 5 s futures")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
