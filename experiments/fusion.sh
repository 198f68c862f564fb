#!/usr/bin/env bash
# Non-conditional (fusion=none) against early fusion on one synthetic world, same budget.
#
#   bash experiments/fusion.sh [OUT] [NUM_SCENARIOS] [EPOCHS] [LR]
#
# Makes a world of reactive traffic (womd-prep synth), prepares it (windows, maps, cache),
# trains both networks with the paper's architecture and schedule for EPOCHS epochs (4: about
# 5 minutes each on 2 cores), and evaluates both on the test split: OUT/eval/prediction.md
# and OUT/eval/prediction.png. A rerun reuses the world and the cache.
set -euo pipefail
OUT=${1:-outputs/fusion_experiment}
SCENARIOS=${2:-120}
EPOCHS=${3:-4}
LR=${4:-1e-3}  # above the paper's 2e-4: the budget here is a few epochs, not 30
BIN=.venv/bin
POOL="executor=process executor.workers=2 progress=false"

$BIN/womd-prep synth out=$OUT/world num_scenarios=$SCENARIOS duration_s=20 seed=1 \
    scenarios_per_shard=10 $POOL
$BIN/womd-prep stage=windows "+stages=[windows,maps,cache]" input=$OUT/world out=$OUT $POOL
for fusion in none early; do
    $BIN/python train.py fusion=$fusion data.root=$OUT data.prepare=null \
        trainer.max_epochs=$EPOCHS model.lr=$LR hydra.run.dir=$OUT/train/$fusion
done
$BIN/python evaluate.py report=prediction data.root=$OUT data.prepare=null out=$OUT/eval \
    "report.checkpoints=[$OUT/train/none/checkpoints/last.ckpt,$OUT/train/early/checkpoints/last.ckpt]"
