"""Max-ent IRL on a synthetic world's own decision records, against its planted weights:
stage a of :mod:`cpbp.planning.recovery` on one world folder.

``python evaluate.py report=world_irl report.world=WORLD``: the world records every AV
decision (``av_decisions.parquet``: the features of all proposals and the draw), so the
estimator is checked against the truth without the pipeline in between. Prints the planted
and learned weights, their cosine similarity, and the top-3 accuracy of the AV's held-out
choices under each.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from cpbp.parts import group_option
from cpbp.planning.recovery import StageResult, planted_weights_of, world_stage
from womd_tools.behaviour.features import feature_names


def world_irl_report(cfg: DictConfig) -> StageResult:
    world = Path(cfg.report.world)
    result = world_stage(world, group_option("ranker", cfg.report.ranker))
    planted = planted_weights_of(world)
    fitted, held = result.fit_decisions, result.test_decisions
    print(f"{fitted} AV decisions of {world} fitted, {held} held out")
    print(f"{'feature':26s} {'planted':>8s} {'learned':>8s}")
    for name, w in zip(feature_names(), planted, strict=True):
        print(f"{name:26s} {w:8.2f} {result.weights[name]:8.2f}")
    print(f"cosine similarity {result.cosine:.3f}; every sign right: {result.signs_right}")
    for name, hit in (("planted", result.top3_planted), ("learned", result.top3_learned)):
        print(f"top-3 accuracy of the held-out choices under the {name} weights: {100 * hit:.1f} %")
    return result
