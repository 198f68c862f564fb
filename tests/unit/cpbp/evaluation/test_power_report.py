"""The power report over seeds: means and t-intervals it did not compute the inputs from,
the NN-against-IRL verdict both ways, and the recovery rows against their targets."""

from __future__ import annotations

import json

import pytest

from cpbp.evaluation.power import write_report


def _row(top3: float, half: float = 0.03) -> dict[str, float]:
    return {
        "top3_accuracy": top3,
        "top3_accuracy_low": top3 - half,
        "top3_accuracy_high": top3 + half,
        "top3_min_fde": 3.0,
        "top3_min_fde_low": 2.5,
        "top3_min_fde_high": 3.5,
    }


def _study(root, nn: list[float], irl: list[float]) -> None:
    for seed, (a, b) in enumerate(zip(nn, irl, strict=True), start=1):
        folder = root / "planning" / f"seed{seed}"
        folder.mkdir(parents=True)
        rows = {
            "oracle/planted": _row(0.57),
            "oracle/maxent": _row(b),
            "oracle/NN classifier": _row(a),
        }
        (folder / "planning.json").write_text(json.dumps(rows))
        (folder / "counts.json").write_text(
            json.dumps({"irl_windows": 1000, "test_windows": 1000 + seed})
        )
    stage = {"fit_decisions": 900, "signs_right": True, "top3_learned": 0.6, "top3_planted": 0.6}
    recovery = {
        str(seed): [
            stage | {"stage": "a", "cosine": 0.99, "extra": {}},
            stage | {"stage": "b", "cosine": cosine, "extra": {"label_is_draw": 0.9}},
        ]
        for seed, cosine in ((1, 0.96), (2, 0.94), (3, 0.97))
    }
    (root / "eval" / "recovery").mkdir(parents=True)
    (root / "eval" / "recovery" / "recovery.json").write_text(json.dumps(recovery))
    (root / "times.tsv").write_text("recovery\t100\nplanning seed 1\t20\n")


def test_a_gap_of_five_points_on_every_seed_is_real(tmp_path):
    _study(tmp_path, nn=[0.45, 0.46, 0.44], irl=[0.40, 0.41, 0.39])
    text = write_report(tmp_path).read_text()
    assert "+5.0 ± 0.0 points over 3 seeds (by seed +5.0, +5.0, +5.0)" in text
    assert "apart on 0 of 3" in text  # each seed's +-3 point intervals still overlap
    assert "**real**" in text
    assert "| oracle/maxent | 40.0 ± 2.5 |" in text  # mean 0.40, sd 0.01, t(2) 4.303 / sqrt 3
    assert "seed 3: 1000 IRL / 1003 test" in text
    assert (tmp_path / "top3.png").stat().st_size > 0


def test_a_gap_that_changes_sign_is_not_told_apart_and_recovery_rows_say_their_targets(tmp_path):
    _study(tmp_path, nn=[0.45, 0.36, 0.41], irl=[0.40, 0.41, 0.40])
    text = write_report(tmp_path).read_text()
    assert "not told apart from zero" in text
    b_row = next(line for line in text.splitlines() if line.startswith("| b |"))
    assert "| ≥ 0.95 | no |" in b_row  # seed 2's 0.94 misses it
    assert "0.957 ±" in b_row
    assert "90.0 ± 0.0 %" in b_row


def test_no_planning_figures_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="run study=power first"):
        write_report(tmp_path)


def _networks(root, cmp: list[float], noncond: list[float], test_windows: int = 0) -> None:
    """The CMP networks' planning report per seed, on the seed's windows (or others)."""
    for seed, (a, b) in enumerate(zip(cmp, noncond, strict=True), start=1):
        folder = root / "planning_cmp" / f"seed{seed}"
        folder.mkdir(parents=True)
        rows = {"cmp/maxent": _row(a), "noncond/maxent": _row(b)}
        (folder / "planning.json").write_text(json.dumps(rows))
        windows = test_windows or 1000 + seed
        (folder / "counts.json").write_text(
            json.dumps({"irl_windows": 1000, "test_windows": windows})
        )


def test_the_networks_rows_join_their_seeds_rows_and_their_gap_is_judged(tmp_path):
    _study(tmp_path, nn=[0.45, 0.46, 0.44], irl=[0.40, 0.41, 0.39])
    _networks(tmp_path, cmp=[0.38, 0.39, 0.37], noncond=[0.38, 0.37, 0.39])
    text = write_report(tmp_path).read_text()
    assert "| cmp/maxent | 38.0 ± 2.5 |" in text
    assert "| oracle/planted | 57.0 ± 0.0 |" in text  # the first report's rows stay
    gap = next(line for line in text.splitlines() if "cmp/maxent minus noncond/maxent" in line)
    assert "+0.0 ± 5.0 points over 3 seeds (by seed +0.0, +2.0, -2.0)" in gap
    assert "not told apart from zero" in gap
    oracle = next(line for line in text.splitlines() if "oracle/maxent minus cmp/maxent" in line)
    assert "+2.0 ± 0.0" in oracle
    assert "**real**" in oracle


def test_a_networks_report_on_other_windows_is_refused(tmp_path):
    _study(tmp_path, nn=[0.45, 0.46, 0.44], irl=[0.40, 0.41, 0.39])
    _networks(tmp_path, cmp=[0.38, 0.39, 0.37], noncond=[0.38, 0.37, 0.39], test_windows=7)
    with pytest.raises(SystemExit, match="not the same windows"):
        write_report(tmp_path)
