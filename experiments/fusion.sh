#!/usr/bin/env bash
# The fusion experiment (issue 14): none / early / late / early_late CMP networks, SEEDS
# seeds each, on one interactive synthetic world, each trained with early stopping on the
# scenario-level validation split on the logged windows and the world's counterfactual
# samples of them (data.counterfactual_training=true); logged and counterfactual
# minADE/minFDE (all agents and the interacting ones), the followers' response to the plan,
# and planning (max-ent IRL) with cmp-early vs noncond predictions. An ablation trains
# none and early on the logged windows alone (first seed).
#
#   bash experiments/fusion.sh [OUT] [NUM_SCENARIOS] [MAX_EPOCHS] [SEEDS]
#
# Writes OUT/report.md (every table, the wall time of each step), OUT/interaction.md,
# OUT/eval/prediction.{md,json,png}, OUT/eval_logged_only/ and OUT/planning/seed*/. A rerun reuses the world, the
# cache and finished trainings (a run folder with checkpoints/best.ckpt is skipped).
set -euo pipefail
OUT=${1:-outputs/fusion_experiment}
SCENARIOS=${2:-100}
EPOCHS=${3:-8}
SEEDS=${4:-"1 2 3"}
BIN=.venv/bin
POOL="executor=process executor.workers=2 progress=false"
# Dense traffic: twice the vehicles of the default world, so more agents interact with the AV.
TRAFFIC="traffic.vehicle_spacing_m=18 traffic.spawn_rate_per_s=0.25"
# Small enough for a 2-core machine, the same for every variant.
NETWORK="model.dim=64 model.heads=4 model.ff=256 model.lr=1e-3 model.early_stopping_patience=2"
DATA="data.root=$OUT data.prepare=null"
CF="data.counterfactual_training=true"
mkdir -p "$OUT"
TIMES=$OUT/times.tsv
: > "$TIMES"
step() {  # step NAME COMMAND...: runs it and appends its wall time
    local name=$1 start=$SECONDS
    shift
    "$@"
    printf '%s\t%d\n' "$name" $((SECONDS - start)) >> "$TIMES"
}

step world $BIN/womd-prep synth out=$OUT/world num_scenarios=$SCENARIOS duration_s=20 seed=1 \
    scenarios_per_shard=10 $TRAFFIC $POOL
$BIN/womd-prep interaction $OUT/world > $OUT/interaction.md
step prep $BIN/womd-prep stage=windows "+stages=[windows,maps,cache]" input=$OUT/world out=$OUT $POOL
checkpoints=()
for seed in $SEEDS; do
    for fusion in none early late early_late; do
        run=$OUT/train/$fusion-seed$seed
        checkpoints+=("$run/checkpoints/best.ckpt")
        [ -f "$run/checkpoints/best.ckpt" ] && continue
        step "train $fusion seed $seed" $BIN/python train.py fusion=$fusion seed=$seed $DATA $CF \
            $NETWORK trainer.max_epochs=$EPOCHS logger.tensorboard=false test=false hydra.run.dir=$run
    done
done
first=${SEEDS%% *}
ablation=()
for fusion in none early; do
    run=$OUT/train_logged_only/$fusion-seed$first
    ablation+=("$run/checkpoints/best.ckpt")
    [ -f "$run/checkpoints/best.ckpt" ] && continue
    step "train $fusion seed $first, logged only" $BIN/python train.py fusion=$fusion seed=$first \
        $DATA $NETWORK trainer.max_epochs=$EPOCHS logger.tensorboard=false test=false hydra.run.dir=$run
done
list=$(IFS=,; echo "${checkpoints[*]}")
step "evaluate prediction" $BIN/python evaluate.py report=prediction $DATA out=$OUT/eval \
    "report.checkpoints=[$list]"
list=$(IFS=,; echo "${ablation[*]}")
step "evaluate ablation" $BIN/python evaluate.py report=prediction $DATA out=$OUT/eval_logged_only \
    "report.checkpoints=[$list]"
for seed in $SEEDS; do
    step "planning seed $seed" $BIN/python evaluate.py report=planning $DATA \
        out=$OUT/planning/seed$seed "report.predictions=[cmp,noncond]" "report.rankers=[maxent]" \
        report.networks.cmp=$OUT/train/early-seed$seed/checkpoints/best.ckpt \
        report.networks.noncond=$OUT/train/none-seed$seed/checkpoints/best.ckpt report.pictures=0
done
$BIN/python -m cpbp.evaluation.fusion_experiment $OUT
