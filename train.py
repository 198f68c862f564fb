"""Train a cpbp model: ``python train.py model=cmp fusion=early`` or ``python train.py
model=irl prediction=cmp prediction.checkpoint=CKPT cost=maxent`` (see conf/train.yaml)."""

from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig


@hydra.main(config_path="conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    from cpbp.training.run import train, train_irl

    output_dir = Path(HydraConfig.get().runtime.output_dir)
    if cfg.model.name == "irl":
        train_irl(cfg, output_dir)
    else:
        train(cfg, output_dir)


if __name__ == "__main__":
    main()
