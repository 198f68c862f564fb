"""Max-ent IRL on a synthetic world's own decision records, against its planted weights.

``python evaluate.py report=world_irl report.world=WORLD``: the world records every AV
decision (``av_decisions.parquet``: the features of all proposals and the draw), so the
estimator is checked against the truth without the pipeline in between. Prints the planted
and learned weights, their cosine similarity, and the top-3 accuracy of the AV's own choices
under each.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
from omegaconf import DictConfig

from cpbp.planning.irl import fit_weights
from womd_tools.behaviour.features import FEATURE_NAMES
from womd_tools.errors import InputError


def world_irl_report(cfg: DictConfig) -> dict[str, float]:
    world = Path(cfg.report.world)
    decisions, settings = world / "av_decisions.parquet", world / "world.json"
    for path in (decisions, settings):
        if not path.is_file():
            raise InputError(f"{path}: missing; report.world must be a womd-prep synth folder")
    table = pl.read_parquet(decisions)
    features = np.asarray(table.get_column("features").to_list(), dtype=np.float64)
    valid = np.asarray(table.get_column("valid").to_list(), dtype=bool)
    choice = table.get_column("choice").to_numpy()
    planted = json.loads(settings.read_text())["planted_weights"]
    learned = fit_weights(
        features,
        valid,
        choice,
        steps=cfg.report.steps,
        weight_decay=cfg.report.weight_decay,
        seed=cfg.seed,
    )
    w = np.array([planted[n] for n in FEATURE_NAMES])
    cosine = float(learned @ w / (np.linalg.norm(learned) * np.linalg.norm(w)))
    print(f"{len(choice)} AV decisions of {world}")
    print(f"{'feature':26s} {'planted':>8s} {'learned':>8s}")
    for name, a, b in zip(FEATURE_NAMES, w, learned, strict=True):
        print(f"{name:26s} {a:8.2f} {b:8.2f}")
    print(f"cosine similarity {cosine:.3f}")
    result = {"cosine": cosine}
    for name, weights in (("planted", w), ("learned", learned)):
        cost = np.where(valid, features @ weights, np.inf)
        top3 = np.argsort(cost, axis=1)[:, :3]
        hit = float((top3 == choice[:, None]).any(axis=1).mean())
        result[f"top3_{name}"] = hit
        print(f"top-3 accuracy of the AV's choices under the {name} weights: {100 * hit:.1f} %")
    return result
