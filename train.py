"""Train a cpbp model: ``python train.py model=cmp fusion=early`` (stage 1, the CMP network)
or ``python train.py model=irl prediction=cmp prediction.checkpoint=CKPT ranker=maxent``
(stage 2, the planning cost). Settings: conf/train.yaml."""

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cpbp.training.run import train, train_irl
    from womd_tools.errors import WomdError

    output_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        if cfg.model.name == "irl":
            train_irl(cfg, output_dir)
        else:
            train(cfg, output_dir)
    except WomdError as err:  # bad data, settings or checkpoint: one line, no traceback
        raise SystemExit(f"train.py: error: {err}") from None


if __name__ == "__main__":
    main()
