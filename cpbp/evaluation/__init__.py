"""What ``python evaluate.py`` runs: the report function ``report._target_`` names (each
``conf/report/NAME.yaml`` names its own), called with the composed config."""

from __future__ import annotations

from omegaconf import DictConfig

from cpbp.parts import function


def run(cfg: DictConfig) -> None:
    function(cfg.report, "report")(cfg)
