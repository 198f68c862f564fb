"""The synthetic world seen through a driver's window: its proposals (in the window's AV
frame) as the world's AV scripts along its route (:func:`scripts`, what the AV then
follows), and the world's own traffic and pedestrians rolled out under each as the
window's oracle (:class:`WorldRollouts`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from cpbp.closed_loop.loop import Window
from cpbp.planning.predictors import Batch, Predicted
from womd_tools.behaviour.frenet import Proposals
from womd_tools.timing import STEP_S

if TYPE_CHECKING:
    from cpbp.closed_loop.synthetic import SyntheticWorld


def scripts(run: SyntheticWorld, window: Window, plans: Proposals) -> tuple[np.ndarray, ...]:
    """The proposals as the world's AV scripts ``(s, d, v, d')`` along its route now, each
    ``(M, T)`` (:meth:`~womd_tools.synth.scene.Scene.along_av_route`)."""
    s, d = run.scene.along_av_route(window.to_world(plans.xy[0]))
    return s, d, plans.speed[0], np.gradient(d, STEP_S, axis=-1)


@dataclass
class WorldRollouts:
    """The synthetic world's oracle: its own traffic and pedestrians rolled out under each
    of a driver's proposals, for the slots of the window at step ``t``."""

    run: SyntheticWorld
    window: Window
    t: int
    name = "oracle (world rollouts)"

    def predict(self, batch: Batch, plans: Proposals) -> Predicted:
        run, window = self.run, self.window
        rolled = run.scene.rollouts(scripts(run, window, plans), self.t)
        m, steps = plans.xy.shape[1], plans.xy.shape[2]
        others = window.slots[1:]
        xy = np.zeros((m, len(others), steps, 2))
        heading = np.zeros((m, len(others), steps))
        valid = np.zeros((len(others), steps), bool)
        for k, agent in enumerate(others.tolist()):
            if agent < 0:
                continue
            if agent < run.vehicles:
                row = np.searchsorted(rolled.agents, agent)
                if row >= len(rolled.agents) or rolled.agents[row] != agent:
                    continue  # beyond the rollout radius: it cannot reach the AV in time
                xy[:, k], heading[:, k] = window.to_av(rolled.xy[:, row], rolled.heading[:, row])
                valid[k] = rolled.valid[0, row]
            else:
                p = agent - run.vehicles
                xy[:, k], _ = window.to_av(rolled.ped_xy[:, p], np.zeros((m, steps)))
                valid[k] = rolled.ped_shown[0, p]
        return Predicted(
            xy=xy[None, :, None],
            heading=heading[None, :, None],
            valid=valid[None],
            probability=np.ones((1, m, 1)),
        )
