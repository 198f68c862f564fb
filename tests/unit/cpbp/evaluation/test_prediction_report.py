"""The prediction report on real checkpoints, and the fusion experiment's verdicts."""

from __future__ import annotations

import json
from pathlib import Path

from hydra import compose, initialize_config_dir
from PIL import Image

from cpbp.evaluation.fusion_experiment import prediction_targets, response_table
from cpbp.evaluation.prediction import prediction_report, run_label
from tests.networks import smoke_checkpoint

CONF = Path(__file__).resolve().parents[4] / "conf"


def _compose(name: str, *overrides: str):
    with initialize_config_dir(str(CONF), version_base="1.3"):
        return compose(name, overrides=list(overrides))


def test_runs_are_grouped_by_their_folder_and_the_scene_is_drawn(synth_cache, tmp_path):
    checkpoints = []
    for run in ("none-seed1", "early-av-seed1"):
        fusion = run.split("-")[0]
        extra = ["model.plan_frame=av"] if run.startswith("early-av") else []
        checkpoints.append(smoke_checkpoint(synth_cache, tmp_path / run, fusion, *extra))
    out = tmp_path / "eval"
    cfg = _compose(
        "evaluate",
        "report=prediction",
        f"data.root={synth_cache}",
        "data.prepare=null",
        f"out={out}",
        f"report.checkpoints=[{','.join(checkpoints)}]",
        "report.group_by=run",
    )
    prediction_report(cfg)
    rows = json.loads((out / "prediction.json").read_text())
    assert [r["fusion"] for r in rows] == [
        "none",
        "early-av",
        "constant velocity",
        "CTRV",
        "constant speed along own lane",
        "decaying acceleration along own lane",
    ]
    table = (out / "prediction.md").read_text()
    assert "| early-av | 1 |" in table
    assert "| constant velocity | 1 |" in table
    # The baselines ignore the plan and have one mode: no spread, no response.
    baseline = rows[2]
    assert baseline["logged_all_mode_spread"] == 0.0
    if "followers" in baseline:
        assert baseline["follower_gap_predicted_m"] == 0.0
    # A smoke network is not yet better than its prior: the figures tell them apart anyway.
    assert rows[0]["logged_all_ade"] != rows[2]["logged_all_ade"]
    assert all(0.0 <= r["logged_all_miss_rate"] <= 1.0 for r in rows)
    assert "Calibration" in table
    with Image.open(out / "conditioning.png") as picture:
        assert picture.size[0] > 800
    none = rows[0]
    if "followers" in none:  # the non-conditional network cannot respond
        assert none["follower_gap_predicted_m"] == 0.0


def test_run_label_drops_the_seed():
    assert run_label(Path("o/train/early-av-seed12/checkpoints/last.ckpt")) == "early-av"
    assert run_label(Path("o/train/demo/checkpoints/last.ckpt")) == "demo"


def test_the_verdicts_say_met_or_missed_with_the_numbers():
    def row(fusion, ratio, cf, logged):
        return {
            "fusion": fusion,
            "follower_gap_predicted_m": ratio * 10.0,
            "follower_gap_true_m": 10.0,
            "counterfactual_interacting_min_ade": cf,
            "logged_all_min_ade": logged,
        }

    good = [row("none", 0.0, 2.0, 1.5) for _ in range(3)]
    good += [row("early", r, 1.6 + d, 1.5) for r, d in ((0.6, 0.0), (0.62, 0.01), (0.58, 0.02))]
    lines = prediction_targets(good)
    assert len(lines) == 3
    assert all("**met**" in line for line in lines), lines
    bad = good[:3] + [row("early", r, 1.95, 1.6) for r in (0.2, 0.6, 0.3)]
    lines = prediction_targets(bad)
    assert all("**missed**" in line for line in lines), lines
    assert "| early | 3 |" in "\n".join(response_table(bad))
