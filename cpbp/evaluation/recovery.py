"""The recovery report: the staged recovery of the planted cost (:mod:`cpbp.planning.recovery`)
on several synthetic worlds, one per seed. Writes ``<out>/recovery.md`` and
``recovery.json``.

``python evaluate.py report=recovery [report.seeds=[1,2,3]] [report.num_scenarios=200]``

Per seed, under ``report.root/seed_S/``: the world (``womd-prep synth``), its windows, maps
and cache (``womd-prep``), stage a and b, and, with ``report.cmp.train=true``, an
early-fusion CMP network trained on the seed's cache (``train.py`` in a subprocess, its run
folder ``cmp/``) for stage c. Everything already made is reused, so an interrupted report
resumes where it stopped.
"""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import DictConfig

from cpbp.parts import group_option
from cpbp.planning.predictors import CMPPredictor, LoggedFuturePredictor, Predictor
from cpbp.planning.recovery import StageResult, pipeline_stage, planted_weights_of, world_stage
from cpbp.settings import check_common, settings_of
from womd_tools.behaviour.features import cost_features, feature_names
from womd_tools.cache.store import cache_dir
from womd_tools.configs import check_ranges, within
from womd_tools.errors import ConfigError
from womd_tools.jobs.prepare import prepare
from womd_tools.jobs.synth_job import compose_synth, run_synth

REPO = Path(__file__).resolve().parents[2]


def _prepared(r: Settings, seed: int) -> tuple[Path, Path]:
    """The seed's world and cache folder (made if missing)."""
    root = Path(r.root) / f"seed_{seed}"
    world = root / "world"
    # Paths quoted: Hydra's override grammar reads a bare "=" in a value as an error.
    synth = [f"out='{world}'", f"num_scenarios={r.num_scenarios}", f"duration_s={r.duration_s}"]
    synth += [f"seed={seed}", "progress=false", *r.synth]
    run_synth(compose_synth(synth))
    stages = ["stage=windows", "+stages=[windows,maps,cache]", "progress=false"]
    prepare([f"input='{world}'", f"out='{root}'", *stages, *r.prep])
    return world, cache_dir(root, None)


def _trained_cmp(r: Settings, seed: int) -> Path:
    """An early-fusion CMP checkpoint trained on the seed's cache (trained if missing)."""
    run = Path(r.root) / f"seed_{seed}" / "cmp"
    checkpoint = run / "checkpoints" / "best.ckpt"
    if not checkpoint.is_file():
        command = [sys.executable, str(REPO / "train.py"), "model=cmp", "fusion=early"]
        command += [f"data.root='{run.parent}'", "data.prepare=null", f"seed={seed}"]
        command += [f"hydra.run.dir='{run}'", "test=false", *r.cmp.overrides]
        print("stage c: " + " ".join(command[1:]), flush=True)
        subprocess.run(command, check=True, cwd=REPO)
    return checkpoint


def _stages(r: Settings, seed: int) -> list[StageResult]:
    world, folder = _prepared(r, seed)
    ranker = group_option("ranker", r.ranker)
    predictors: dict[str, Predictor] = {"b": LoggedFuturePredictor()}
    if r.cmp.train:
        predictors["c"] = CMPPredictor(_trained_cmp(r, seed), conditional=True)
    results = [world_stage(world, ranker)]
    for stage, predictor in predictors.items():
        results.append(pipeline_stage(stage, folder, world, predictor, ranker, r.max_windows))
    return results


STAGES = {
    "a": "world rollouts + drawn labels (av_decisions.parquet)",
    "b": "pipeline, logged futures (oracle) + end-point labels",
    "c": "pipeline, trained CMP early fusion + end-point labels",
}
TARGETS = {"a": 0.98, "b": 0.95, "c": 0.9}


def _summary(by_seed: dict[int, list[StageResult]]) -> list[str]:
    lines = [
        "| stage | seeds | decisions fitted (mean) | cosine mean ± sd (min) | target | cosine, "
        "acc + jerk summed | all signs right | top-3 learned | top-3 planted | label = draw |",
        "|---|---:|---:|---|---:|---|---|---:|---:|---:|",
    ]
    for stage in STAGES:
        rows = [s for results in by_seed.values() for s in results if s.stage == stage]
        if not rows:
            continue
        cos = np.array([s.cosine for s in rows])
        merged = np.array([s.cosine_merged for s in rows])
        draw = [s.extra["label_is_draw"] for s in rows if "label_is_draw" in s.extra]
        lines.append(
            f"| {stage}: {STAGES[stage]} | {len(rows)} | "
            f"{np.mean([s.fit_decisions for s in rows]):.0f} | "
            f"{cos.mean():.3f} ± {cos.std():.3f} ({cos.min():.3f}) | ≥ {TARGETS[stage]} | "
            f"{merged.mean():.3f} ± {merged.std():.3f} ({merged.min():.3f}) | "
            f"{sum(s.signs_right for s in rows)} of {len(rows)} | "
            f"{100 * np.mean([s.top3_learned for s in rows]):.1f} % | "
            f"{100 * np.mean([s.top3_planted for s in rows]):.1f} % | "
            + (f"{100 * np.mean(draw):.1f} % |" if draw else "- |")
        )
    return lines


def _per_seed(by_seed: dict[int, list[StageResult]], planted: np.ndarray) -> list[str]:
    names = [f.short for f in cost_features()]
    lines = [
        "| seed | stage | " + " | ".join(names) + " | cosine | top-3 learned [95 %] | "
        "top-3 planted [95 %] |",
        "|---|---|" + "---:|" * (len(names) + 3),
        "| | planted | " + " | ".join(f"{w:.2f}" for w in planted) + " | 1 | | |",
    ]
    for seed, results in by_seed.items():
        for s in results:
            lo, hi = s.top3_learned_interval
            plo, phi = s.top3_planted_interval
            lines.append(
                f"| {seed} | {s.stage} | "
                + " | ".join(f"{s.weights[n]:.2f}" for n in feature_names())
                + f" | {s.cosine:.3f} | {100 * s.top3_learned:.1f} [{100 * lo:.0f}, {100 * hi:.0f}]"
                f" | {100 * s.top3_planted:.1f} [{100 * plo:.0f}, {100 * phi:.0f}] |"
            )
    return lines


@dataclass(frozen=True, slots=True)
class CmpStage:
    """Stage c: an early-fusion CMP per seed (minutes on a CPU), with these train.py
    overrides."""

    train: bool = False
    overrides: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class Settings:
    """``report=recovery``'s settings (conf/report/recovery.yaml)."""

    root: str = "outputs/recovery"
    seeds: tuple[int, ...] = within(0, 2**32 - 1, default=(1, 2, 3))
    num_scenarios: int = within(1, 10_000_000, default=200)
    duration_s: float = within(1, 60, default=20.0, low_open=True)
    synth: tuple[str, ...] = ()  # more womd-prep synth overrides
    prep: tuple[str, ...] = ()  # more womd-prep overrides
    ranker: str = "maxent"
    max_windows: int = within(1, 10_000_000, default=5000)
    cmp: CmpStage = field(default_factory=CmpStage)

    def __post_init__(self) -> None:
        check_ranges(self)


def recovery_report(cfg: DictConfig) -> dict[int, list[StageResult]]:
    check_common(cfg)
    r = settings_of(Settings, cfg.report, "report")
    if not r.seeds:
        raise ConfigError("report.seeds is empty")
    by_seed = {seed: _stages(r, seed) for seed in r.seeds}
    planted = planted_weights_of(Path(r.root) / f"seed_{r.seeds[0]}" / "world")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    text = [
        "# Recovery of the planted cost",
        "",
        f"Worlds of {r.num_scenarios} scenarios of {r.duration_s:g} s, seeds "
        f"{list(r.seeds)}; ranker `{r.ranker}`. Stage a holds out a fifth of the scenarios "
        "for its top-3 accuracies; b and c fit on the train split's irl_eligible decision "
        'windows and score the test split\'s. Top-3 "planted" ranks the same test decisions '
        "by the planted weights over the same features.",
        "",
        *_summary(by_seed),
        "",
        *_per_seed(by_seed, planted),
        "",
    ]
    (out / "recovery.md").write_text("\n".join(text))
    (out / "recovery.json").write_text(
        json.dumps({seed: [asdict(s) for s in res] for seed, res in by_seed.items()}, indent=1)
    )
    print("\n".join(text))
    print(f"wrote {out / 'recovery.md'}")
    return by_seed
