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
from cpbp.models.reactivity import followers, most_likely, slowest_and_fastest

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.lines import Line2D

BatchOf = Callable[[np.ndarray], dict[str, torch.Tensor]]  # cache rows -> their batch
COLOURS = ("#e15759", "#4e79a7", "#59a14f", "#b07aa1", "#9c755f")


def most_reactive_window(cf: Counterfactuals, batch_of: BatchOf) -> tuple[int, int, int]:
    """``(w, slow, fast)``: the decision window whose followers' true response to its
    slowest vs fastest stored plan is the largest (any agent if it has no follower), and
    those plans' indices."""
    slow, fast, _ = slowest_and_fastest(cf)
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
    (label -> network); ``batch_of(rows)`` gives the cache rows' batch. The view is cropped
    to the AV and its followers (bold); other agents are drawn faint."""
    w, slow, fast = most_reactive_window(cf, batch_of)
    window = batch_of(cf.rows[[w]])
    history = window["agent_history"][0].numpy()
    hist_ok = window["agent_history_valid"][0].numpy()
    now = history[:, -1, :2]
    follows = np.zeros(len(history), bool)
    follows[1:] = followers(window)[0]
    routes, route_ok = window["routes"][0].float().numpy(), window["routes_valid"][0].numpy()
    predicted = {
        label: {k: most_likely(net)(window, cf.plan[[w], k])[0] for k in (slow, fast)}
        for label, net in networks.items()
    }  # label -> plan -> (N, T, 2) displacements
    fig, axes = plt.subplots(2, 1, figsize=(11, 7.5), sharex=True, sharey=True)
    titles = ("slowest plan (the AV yields)", "fastest plan (the AV goes)")
    seen: list[np.ndarray] = [now[follows] if follows.any() else now]
    for ax, k, title in zip(axes, (slow, fast), titles, strict=True):
        for slot in range(routes.shape[0]):
            for r in range(routes.shape[1]):
                ok = route_ok[slot, r]
                if ok.any():
                    ax.plot(routes[slot, r, ok, 0], routes[slot, r, ok, 1], color="#e4e4e4", lw=0.7)
        plan = cf.plan[w, k]
        ax.plot(plan[:, 0], plan[:, 1], color="#f28e2b", lw=3, label="AV plan")
        ax.plot(plan[-1, 0], plan[-1, 1], "s", color="#f28e2b", ms=7)
        seen.append(plan[:, :2])
        for slot in range(1, len(history)):
            ok = hist_ok[slot]
            if not ok[-1]:
                continue
            bold = bool(follows[slot])
            ax.plot(*history[slot, ok, :2].T, color="#7f7f7f", lw=1.5 if bold else 0.8)
            ax.plot(*now[slot], "o", color="#555555" if bold else "#bbbbbb", ms=5 if bold else 3)
            true_ok = cf.future_valid[w, k, slot]
            if true_ok.any():
                xy = cf.future[w, k, slot, true_ok]
                ax.plot(*xy.T, "k--", lw=1.4 if bold else 0.6, alpha=1.0 if bold else 0.4)
                if bold:
                    ax.plot(*xy[-1], "kx", ms=8)
                    seen.append(xy)
            for colour, label in zip(COLOURS, predicted, strict=False):
                xy = predicted[label][k][slot - 1] + now[slot]
                ax.plot(
                    *xy.T,
                    color=colour,
                    lw=2 if bold else 0.7,
                    alpha=0.9 if bold else 0.4,
                    label=label if bold else None,
                )
                if bold:
                    ax.plot(*xy[-1], "o", color=colour, ms=5)
                    seen.append(xy)
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        unique["true future (x: at 5 s)"] = Line2D([], [], color="k", ls="--", marker="x")
        ax.legend(unique.values(), unique.keys(), fontsize=8, loc="upper left")
        ax.set_title(f"{title}: final speed {plan[-1, 3]:.1f} m/s")
        ax.set_ylabel("y (m, AV frame)")
    axes[1].set_xlabel("x (m, AV frame); followers of the AV bold")
    points = np.concatenate(seen)
    axes[0].set_xlim(points[:, 0].min() - 10, points[:, 0].max() + 10)
    centre = float(np.median(points[:, 1]))
    axes[0].set_ylim(centre - 7, centre + 7)
    fig.suptitle("One scene under two plans: predicted (most likely mode) and true 5 s futures")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
