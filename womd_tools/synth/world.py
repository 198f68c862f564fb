"""One synthetic scenario: a road, reactive traffic, pedestrians, and an AV that chooses its
behaviour by the max-ent rule from a planted linear cost. The world's public face; its parts,
one module each:

- :mod:`~womd_tools.synth.config`: the settings (:class:`WorldConfig`);
- :mod:`~womd_tools.synth.scene`: the scene and its state, the traffic step, rollouts;
- :mod:`~womd_tools.synth.observe`: what the AV observes (what the cache's window holds);
- :mod:`~womd_tools.synth.driver`: the driver seam; :mod:`~womd_tools.synth.planted`: the
  planted driver, the world's own AV;
- :mod:`~womd_tools.synth.recording`: tracks, decisions and counterfactuals;
- :mod:`~womd_tools.synth.loop`: time, for any driver.

Agents are observed as the recorded tracks show them: within ``view_radius_m`` of the AV
and not in one of their occlusion gaps (drawn when the scenario starts).
"""

from __future__ import annotations

import numpy as np

from womd_tools.behaviour.frenet import Lateral
from womd_tools.synth.config import WorldConfig
from womd_tools.synth.loop import drive
from womd_tools.synth.planted import PlantedDriver
from womd_tools.synth.recording import Counterfactual, Recorder, Recording
from womd_tools.synth.scene import Scene

__all__ = ["Counterfactual", "Recording", "WorldConfig", "reaction_to_av", "simulate"]


def simulate(index: int, scenario_id: str, layout: str, seed: int, cfg: WorldConfig) -> Recording:
    """Scenario ``index`` of the world ``seed``, driven by the planted driver."""
    rng = np.random.default_rng([seed, index])
    scene = Scene(rng, layout, cfg)
    recorder = Recorder(scene, side_rng=np.random.default_rng([seed, index, 2]))
    planted = PlantedDriver(cfg, rng)  # the scene's generator: its draws and arrivals interleave
    drive(scene, planted, cfg.num_steps, recorder.on_step, recorder.on_decision)
    return recorder.recording(scenario_id, layout)


def reaction_to_av(
    seed: int, index: int, layout: str, cfg: WorldConfig, at_step: int
) -> np.ndarray:
    """How far the other agents' positions 5 s ahead move when the AV, at ``at_step``,
    keeps its lane at the speed limit instead of stopping: ``(N,)`` metres per agent
    rolled out (the world is simulated with the planted AV up to ``at_step``)."""
    rng = np.random.default_rng([seed, index])
    scene = Scene(rng, layout, cfg)
    planted = PlantedDriver(cfg, rng)
    drive(scene, planted, at_step + 1)
    props, _, _ = planted.proposals(scene)
    keep = np.flatnonzero(props.lateral == Lateral.KEEP)
    fastest, stopping = keep[np.argmax(props.target_speed[0, keep])], keep[0]
    rolled = scene.rollouts(planted.script(props), at_step)
    xy, valid = rolled.xy, rolled.valid
    both = valid[fastest, 1:, -1] & valid[stopping, 1:, -1]
    moved: np.ndarray = np.linalg.norm(xy[fastest, 1:, -1] - xy[stopping, 1:, -1], axis=-1)
    reacted: np.ndarray = moved[both]
    return reacted
