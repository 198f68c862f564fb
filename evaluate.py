"""Evaluate: ``python evaluate.py report=prediction 'report.checkpoints=[CKPT]'`` (prediction
metrics of CMP checkpoints) or ``python evaluate.py report=planning
report.networks.cmp=CKPT`` (the planning report). Settings: conf/evaluate.yaml."""

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="conf", config_name="evaluate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cpbp.evaluation import run
    from womd_tools.errors import WomdError

    try:
        run(cfg)
    except WomdError as err:  # bad data, settings or checkpoint: one line, no traceback
        raise SystemExit(f"evaluate.py: error: {err}") from None


if __name__ == "__main__":
    main()
