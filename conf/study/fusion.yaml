# The fusion experiment (issues 14 and 26): CMP networks of every fusion on one dense
# interactive synthetic world, trained with counterfactual pairs for a fixed number of
# epochs and scored at their last state (last.ckpt); then the prediction report, the
# variants' report, planning (max-ent IRL) with cmp-early against noncond per seed, and
# ROOT/report.md with each target met or missed. About an hour on a 2-core CPU.
#   python study.py study=fusion [study.root=...] [study.seeds=[1,2,3]] [study.epochs=4]
root: outputs/fusion_experiment
seeds: [1, 2, 3]
parallel: 2            # trainings at a time, one thread each: a 2-core machine
num_scenarios: 100
epochs: 4
pool: [executor=process, executor.workers=2, progress=false]
# Dense traffic: twice the vehicles of the default world, so more agents interact with the AV.
traffic: [traffic.vehicle_spacing_m=18, traffic.spawn_rate_per_s=0.25]
data: ["data.root=${study.root}", data.prepare=null]
# Small enough for a 2-core machine, the same for every variant.
training:
  - ${study.data}
  - data.counterfactual_training=true
  - [model.dim=64, model.heads=4, model.ff=256, model.lr=1e-3]
  - "trainer.max_epochs=${study.epochs}"
  - [logger.tensorboard=false, test=false]
steps:
  - name: world
    run: womd-prep
    args: [synth, "out=${study.root}/world", "num_scenarios=${study.num_scenarios}", duration_s=20, seed=1,
           scenarios_per_shard=10, "${study.traffic}", "${study.pool}"]
  - name: interaction
    run: womd-prep
    args: [interaction, "${study.root}/world"]
    stdout: "${study.root}/interaction.md"
  - name: prep
    run: womd-prep
    args: [stage=windows, "+stages=[windows,maps,cache]", "input=${study.root}/world", "out=${study.root}",
           "${study.pool}"]
  # none and early (the plan as each agent sees it) for every seed; the rest once
  - name: "train/none-seed{seed}"
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={seed}"
      - fusion=none
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/none-seed{seed}"
  - name: "train/early-seed{seed}"
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={seed}"
      - fusion=early
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/early-seed{seed}"
  - name: train/late
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=late
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/late-seed{first_seed}"
  - name: train/early_late
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=early_late
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/early_late-seed{first_seed}"
  # the paper's encoding: the plan in the AV frame
  - name: train/early-av
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=early
      - model.plan_frame=av
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/early-av-seed{first_seed}"
  # no reaction head: the conditioned encoding decoded directly
  - name: train/early-no_offset
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=early
      - model.plan_offset=false
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/early-no_offset-seed{first_seed}"
  # no counterfactual pairs (the later setting wins)
  - name: train/early-logged_only
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=early
      - "${study.training}"
      - data.counterfactual_training=false
      - "hydra.run.dir=${study.root}/train/early-logged_only-seed{first_seed}"
  # the plan path at the scene's learning rate
  - name: train/early-plan_lr_1x
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={first_seed}"
      - fusion=early
      - model.plan_lr_scale=1
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/early-plan_lr_1x-seed{first_seed}"
  - name: evaluate prediction
    run: evaluate
    args:
      - report=prediction
      - "${study.data}"
      - "out=${study.root}/eval"
      - "report.checkpoints=[{seeds:${study.root}/train/none-seed%/checkpoints/last.ckpt},{seeds:${study.root}/train/early-seed%/checkpoints/last.ckpt}]"
  - name: evaluate variants
    run: evaluate
    args:
      - report=prediction
      - "${study.data}"
      - "out=${study.root}/eval_variants"
      - report.group_by=run
      - report.pictures=false
      - "report.checkpoints=[${study.root}/train/none-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/late-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early_late-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early-av-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early-no_offset-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early-logged_only-seed{first_seed}/checkpoints/last.ckpt,${study.root}/train/early-plan_lr_1x-seed{first_seed}/checkpoints/last.ckpt]"
  - name: "planning seed {seed}"
    run: evaluate
    args:
      - report=planning
      - "${study.data}"
      - "out=${study.root}/planning/seed{seed}"
      - "report.predictions=[cmp,noncond]"
      - "report.rankers=[maxent]"
      - "report.networks.cmp=${study.root}/train/early-seed{seed}/checkpoints/last.ckpt"
      - "report.networks.noncond=${study.root}/train/none-seed{seed}/checkpoints/last.ckpt"
      - report.pictures=0
  - name: report
    run: module
    args: [cpbp.evaluation.fusion_experiment, "${study.root}"]
    stdout: "${study.root}/report.stdout"
