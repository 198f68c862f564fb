"""A closed-loop run as a GIF: the reference run (the planted driver's, or the log's)
beside another driver's from the same start, the lanes, the agents, the AV and its trail
(matplotlib, Pillow). A run is any closed loop's world
(:class:`~cpbp.closed_loop.loop.World`) that gives ``pedestrian`` and ``lines()`` too."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from cpbp.closed_loop.logs import LogWorld
from cpbp.closed_loop.synthetic import SyntheticWorld
from womd_tools.timing import STEP_S

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.animation import FuncAnimation, PillowWriter
from matplotlib.artist import Artist

VIEW_M = 40.0
EVERY = 3  # steps per frame: 0.3 s
VEHICLE, PEDESTRIAN = np.array([0.23, 0.43, 0.66]), np.array([0.35, 0.63, 0.31])


def animate(
    reference: SyntheticWorld | LogWorld,
    other: SyntheticWorld | LogWorld,
    path: Path,
    names: tuple[str, str],
) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 5), dpi=72)
    artists = []
    for ax, loop, name in zip(axes, (reference, other), names, strict=True):
        for line in loop.lines():
            ax.plot(line[:, 0], line[:, 1], color="#dddddd", lw=0.8)
        ax.set_aspect("equal")
        ax.set_title(name, fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
        others = ax.scatter([], [], s=24)
        (trail,) = ax.plot([], [], color="#f28e2b", lw=2)
        (av,) = ax.plot([], [], "s", color="#f28e2b", ms=7)
        label = ax.text(0.02, 0.95, "", transform=ax.transAxes, fontsize=8, va="top")
        artists.append((ax, loop, others, trail, av, label))
    start, end = reference.start_step, reference.end_step
    frames = list(range(start, end + 1, EVERY))

    def draw(t: int) -> list[Artist]:
        changed: list[Artist] = []
        for ax, loop, others, trail, av, label in artists:
            ego = loop.av
            seen = loop.valid[:, t].copy()
            seen[ego] = False
            others.set_offsets(loop.xy[seen, t] if seen.any() else np.zeros((0, 2)))
            others.set_color(np.where(loop.pedestrian[seen][:, None], PEDESTRIAN, VEHICLE))
            trail.set_data(loop.xy[ego, start : t + 1, 0], loop.xy[ego, start : t + 1, 1])
            x, y = loop.xy[ego, t]
            av.set_data([x], [y])
            ax.set_xlim(x - VIEW_M, x + VIEW_M)
            ax.set_ylim(y - VIEW_M * 0.7, y + VIEW_M * 0.7)
            label.set_text(f"t = {(t - start) * STEP_S:.1f} s, v = {loop.speed[ego, t]:.1f} m/s")
            changed += [others, trail, av, label]
        return changed

    animation = FuncAnimation(fig, draw, frames=frames, blit=False)
    animation.save(path, writer=PillowWriter(fps=10))
    plt.close(fig)
