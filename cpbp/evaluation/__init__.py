"""What ``python evaluate.py`` runs: the report ``report.kind`` names."""

from __future__ import annotations

from omegaconf import DictConfig

from womd_tools.errors import ConfigError


def run(cfg: DictConfig) -> None:
    kind = cfg.report.kind
    if kind == "prediction":
        from cpbp.evaluation.prediction import prediction_report

        prediction_report(cfg)
    elif kind == "world_irl":
        from cpbp.evaluation.world_irl import world_irl_report

        world_irl_report(cfg)
    elif kind == "planning":
        from cpbp.evaluation.planning import planning_report

        planning_report(cfg)
    elif kind == "closed_loop":
        from cpbp.evaluation.closed_loop_report import closed_loop_report

        closed_loop_report(cfg)
    elif kind == "explore":
        from cpbp.evaluation.explore import explore_report

        explore_report(cfg)
    elif kind == "recovery":
        from cpbp.evaluation.recovery import recovery_report

        recovery_report(cfg)
    else:
        raise ConfigError(
            f"report.kind {kind!r} is not prediction, planning, world_irl, recovery, explore "
            "or closed_loop"
        )
