#!/usr/bin/env bash
# The fusion experiment (issues 14 and 26): CMP networks of every fusion on one interactive
# synthetic world, trained with counterfactual pairs (data.counterfactual_training=true) for
# a fixed number of epochs and scored at their last state (last.ckpt): logged and
# counterfactual minADE/minFDE (all agents and the interacting ones), the followers'
# response to the plan, and planning (max-ent IRL) with cmp-early vs noncond predictions.
#
#   bash experiments/fusion.sh [OUT] [NUM_SCENARIOS] [EPOCHS] [SEEDS] [PARALLEL]
#
# Runs, each SEEDS times: none and early with the plan as each agent sees it. Once (the
# first seed): late, early_late, early with the AV-frame plan (plan_frame=av), and the
# ablations of early: no reaction head (plan_offset=false, the conditioned encoding decoded
# directly), no counterfactual pairs (logged windows alone), the plan path at the scene's
# learning rate (plan_lr_scale=1).
# PARALLEL trainings run at a time, one CPU thread each (default 2, for a 2-core machine).
#
# Writes OUT/report.md (every table, the wall time of each step), OUT/interaction.md,
# OUT/eval/prediction.{md,json,png} and conditioning.png (one scene under its slowest and
# fastest plan), OUT/eval_variants/ and OUT/planning/seed*/. A rerun reuses the world, the
# cache and finished trainings (a run folder holding `done` is skipped).
set -euo pipefail
OUT=${1:-outputs/fusion_experiment}
SCENARIOS=${2:-100}
EPOCHS=${3:-4}
SEEDS=${4:-"1 2 3"}
PARALLEL=${5:-2}
BIN=.venv/bin
POOL="executor=process executor.workers=2 progress=false"
# Dense traffic: twice the vehicles of the default world, so more agents interact with the AV.
TRAFFIC="traffic.vehicle_spacing_m=18 traffic.spawn_rate_per_s=0.25"
# Small enough for a 2-core machine, the same for every variant.
NETWORK="model.dim=64 model.heads=4 model.ff=256 model.lr=1e-3"
DATA="data.root=$OUT data.prepare=null"
mkdir -p "$OUT/logs"
TIMES=$OUT/times.tsv
touch "$TIMES"
step() {  # step NAME COMMAND...: runs it and appends its wall time
    local name=$1 start=$SECONDS
    shift
    "$@"
    printf '%s\t%d\n' "$name" $((SECONDS - start)) >> "$TIMES"
}

[ -f "$OUT/world/counterfactuals.parquet" ] || step world $BIN/womd-prep synth \
    out=$OUT/world num_scenarios=$SCENARIOS duration_s=20 seed=1 scenarios_per_shard=10 \
    $TRAFFIC $POOL
$BIN/womd-prep interaction $OUT/world > $OUT/interaction.md
step prep $BIN/womd-prep stage=windows "+stages=[windows,maps,cache]" input=$OUT/world out=$OUT $POOL

first=${SEEDS%% *}
runs=()  # "NAME SEED OVERRIDES..."
for seed in $SEEDS; do
    runs+=("none $seed fusion=none" "early $seed fusion=early")
done
runs+=(
    "late $first fusion=late"
    "early_late $first fusion=early_late"
    "early-av $first fusion=early model.plan_frame=av"
    "early-no_offset $first fusion=early model.plan_offset=false"
    "early-logged_only $first fusion=early data.counterfactual_training=false"
    "early-plan_lr_1x $first fusion=early model.plan_lr_scale=1"
)
train_one() {  # train_one NAME SEED OVERRIDES...: one training, skipped when done
    local name=$1 seed=$2
    shift 2
    local run=$OUT/train/$name-seed$seed
    [ -f "$run/done" ] && return 0
    local start=$SECONDS
    OMP_NUM_THREADS=1 $BIN/python train.py seed=$seed $DATA data.counterfactual_training=true \
        $NETWORK trainer.max_epochs=$EPOCHS logger.tensorboard=false test=false \
        hydra.run.dir=$run "$@" > "$OUT/logs/$name-seed$seed.log" 2>&1
    printf 'train %s seed %s\t%d\n' "$name" "$seed" $((SECONDS - start)) >> "$TIMES"
    touch "$run/done"
}
export -f train_one
export OUT BIN DATA NETWORK EPOCHS TIMES
printf '%s\n' "${runs[@]}" | xargs -P "$PARALLEL" -I{} bash -c 'train_one {}'

ckpt() { echo "$OUT/train/$1/checkpoints/last.ckpt"; }
main=()
for seed in $SEEDS; do main+=("$(ckpt none-seed$seed)" "$(ckpt early-seed$seed)"); done
variants=("$(ckpt none-seed$first)" "$(ckpt early-seed$first)")  # the reference rows
for name in late early_late early-av early-no_offset early-logged_only early-plan_lr_1x; do
    variants+=("$(ckpt $name-seed$first)")
done
list=$(IFS=,; echo "${main[*]}")
step "evaluate prediction" $BIN/python evaluate.py report=prediction $DATA out=$OUT/eval \
    "report.checkpoints=[$list]"
list=$(IFS=,; echo "${variants[*]}")
step "evaluate variants" $BIN/python evaluate.py report=prediction $DATA out=$OUT/eval_variants report.group_by=run \
    report.pictures=false "report.checkpoints=[$list]"
for seed in $SEEDS; do
    step "planning seed $seed" $BIN/python evaluate.py report=planning $DATA \
        out=$OUT/planning/seed$seed "report.predictions=[cmp,noncond]" "report.rankers=[maxent]" \
        report.networks.cmp=$(ckpt early-seed$seed) report.networks.noncond=$(ckpt none-seed$seed) \
        report.pictures=0
done
$BIN/python -m cpbp.evaluation.fusion_experiment $OUT
