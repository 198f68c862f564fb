"""Train a cpbp model: ``python train.py model=cmp fusion=early`` (stage 1, the CMP network)
or ``python train.py model=irl prediction=cmp prediction.checkpoint=CKPT ranker=maxent``
(stage 2, the planning cost). Settings: conf/train.yaml; the task each model runs is its
``model.task`` (:mod:`cpbp.tasks`). Installed, ``cpbp-train`` is the same program."""

from cpbp.cli import train

if __name__ == "__main__":
    train()
