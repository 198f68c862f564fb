"""A closed-loop run as a GIF: the planted driver's run beside another driver's from the
same start, the road's lanes, the agents, the AV and its trail (matplotlib, Pillow)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from cpbp.planning.closed_loop import Loop

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist

VIEW_M = 40.0
EVERY = 3  # steps per frame: 0.3 s
VEHICLE, PEDESTRIAN = np.array([0.23, 0.43, 0.66]), np.array([0.35, 0.63, 0.31])


def animate(reference: Loop, other: Loop, path: Path, names: tuple[str, str] | None = None) -> None:
    names = names or ("planted driver (reference)", "planner: oracle + learned cost")
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), dpi=72)
    artists = []
    for ax, loop, name in zip(axes, (reference, other), names, strict=True):
        table = loop.world.table
        for route in range(table.xy.shape[0]):
            ax.plot(table.xy[route, :, 0], table.xy[route, :, 1], color="#dddddd", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        others = ax.scatter([], [], s=24)
        (trail,) = ax.plot([], [], color="#f28e2b", lw=2)
        (av,) = ax.plot([], [], "s", color="#f28e2b", ms=7)
        label = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=8, va="top")
        artists.append((ax, loop, others, trail, av, label))
    start, end = reference.cfg.start_step, reference.end_step
    frames = list(range(start, end + 1, EVERY))

    def draw(t: int) -> list[Artist]:
        changed: list[Artist] = []
        for ax, loop, others, trail, av, label in artists:
            seen = loop.valid[1:, t]
            others.set_offsets(loop.xy[1:, t][seen] if seen.any() else np.zeros((0, 2)))
            walking = np.arange(1, loop.xy.shape[0])[seen] >= loop.vehicles
            others.set_color(np.where(walking[:, None], PEDESTRIAN, VEHICLE))
            trail.set_data(loop.xy[0, start : t + 1, 0], loop.xy[0, start : t + 1, 1])
            x, y = loop.xy[0, t]
            av.set_data([x], [y])
            ax.set_xlim(x - VIEW_M, x + VIEW_M)
            ax.set_ylim(y - VIEW_M * 0.7, y + VIEW_M * 0.7)
            label.set_text(f"t = {(t - start) / 10:.1f} s, v = {loop.speed[0, t]:.1f} m/s")
            changed += [others, trail, av, label]
        return changed

    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    animation.save(path, writer=PillowWriter(fps=10))
    plt.close(fig)
