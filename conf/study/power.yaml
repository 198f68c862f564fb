# The paper's evaluation at statistical power (issue 28): per seed a world of num_scenarios
# (20 s each), prepared with half of its scenarios in the test split, the planted cost
# recovered (stages a and b), and planning on the test decision windows with every ranker,
# the planted cost as the ceiling, over logged futures (oracle) and CTRV predictions; the
# closed loop from seed 1; then per seed a conditional (early) and a non-conditional (none)
# CMP network, planning with their predictions, recovery stage c and the closed loop's CMP
# rows. The network steps come last, so a study run before they existed resumes at them.
# A 20 s scenario gives about 2.6 IRL-eligible decision windows, so 1 000 a seed give about
# 1 150 test decision windows (a top-3 interval of about +-3 points) and as many to fit
# seven weights on.
#   python study.py study=power [study.num_scenarios=...] [study.seeds=[1,2,3]]
root: outputs/power
seeds: [1, 2, 3]
num_scenarios: 1000
max_windows: 100000      # every decision window is fitted and scored
closed_loop_scenarios: 50   # per layout: 200 closed-loop starts
parallel: 2              # trainings at a time, one thread each: a 2-core machine
cmp_epochs: 2            # ~6 500 training windows a seed: about 410 steps an epoch
pool: ["executor=process"]
# the test split as large as the fit's: seven weights need far fewer than 1 000 windows
prep: ["executor=process", "split.fractions.train=0.5", "split.fractions.test=0.5"]
data: ["data.prepare=null"]
rankers: "[planted,maxent,maxmargin,manual,idm_mobil,nn_classifier,nn_regressor]"
# the fusion study's network (conf/study/fusion.yaml) with counterfactual pairs, cmp_epochs
# epochs
training:
  - ${study.data}
  - data.counterfactual_training=true
  - [model.dim=64, model.heads=4, model.ff=256, model.lr=1e-3]
  - "trainer.max_epochs=${study.cmp_epochs}"
  - [logger.tensorboard=false, test=false]
# where each seed's networks are (the early one where recovery stage c looks for it); in a
# step that is not per seed, {seed} is the first seed
early: "${study.root}/recovery/seed_{seed}/cmp/checkpoints/best.ckpt"
none: "${study.root}/train/none-seed{seed}/checkpoints/best.ckpt"
steps:
  - name: recovery
    run: evaluate
    args:
      - report=recovery
      - "report.seeds=${study.seeds}"
      - "report.num_scenarios=${study.num_scenarios}"
      - "report.root=${study.root}/recovery"
      - "report.max_windows=${study.max_windows}"
      - "report.synth=${study.pool}"
      - "report.prep=${study.prep}"
      - "out=${study.root}/eval/recovery"
  - name: "planning seed {seed}"
    run: evaluate
    args:
      - report=planning
      - "data.root=${study.root}/recovery/seed_{seed}"
      - "${study.data}"
      - "out=${study.root}/planning/seed{seed}"
      - "report.predictions=[oracle,ctrv]"
      - "report.rankers=${study.rankers}"
      - "report.max_windows=${study.max_windows}"
      - report.pictures=0
  # the closed loop: the planner with seed 1's learned cost and the world's own rollouts,
  # every ranker fitted on seed 1's IRL windows, each from the same starts of a fresh world
  - name: irl
    run: train
    args:
      - model=irl
      - prediction=oracle
      - ranker=maxent
      - "data.root=${study.root}/recovery/seed_{first_seed}"
      - "${study.data}"
      - "hydra.run.dir=${study.root}/irl"
  - name: closed loop
    run: evaluate
    args:
      - report=closed_loop
      - "report.weights=${study.root}/irl/weights.json"
      - "data.root=${study.root}/recovery/seed_{first_seed}"
      - "${study.data}"
      - "report.scenarios=${study.closed_loop_scenarios}"
      - report.animate=[]
      - "out=${study.root}/closed_loop"
  # the networks, per seed: the early one in the folder recovery stage c reads
  - name: "train/early-seed{seed}"
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={seed}"
      - fusion=early
      - "data.root=${study.root}/recovery/seed_{seed}"
      - "${study.training}"
      - "hydra.run.dir=${study.root}/recovery/seed_{seed}/cmp"
  - name: "train/none-seed{seed}"
    run: train
    parallel: true
    threads: 1
    args:
      - "seed={seed}"
      - fusion=none
      - "data.root=${study.root}/recovery/seed_{seed}"
      - "${study.training}"
      - "hydra.run.dir=${study.root}/train/none-seed{seed}"
  # planning under the networks and stage c side by side, once the networks are trained:
  # each scores thousands of windows through a network on one core
  - name: "planning cmp seed {seed}"
    run: evaluate
    parallel: scoring
    threads: 1
    args:
      - report=planning
      - "data.root=${study.root}/recovery/seed_{seed}"
      - "${study.data}"
      - "out=${study.root}/planning_cmp/seed{seed}"
      - "report.predictions=[cmp,noncond]"
      - "report.networks.cmp=${study.early}"
      - "report.networks.noncond=${study.none}"
      - "report.rankers=${study.rankers}"
      - "report.max_windows=${study.max_windows}"
      - report.pictures=0
  # stages a and b again (the same fits), and c with each seed's early network
  - name: recovery c
    run: evaluate
    parallel: scoring
    threads: 1
    args:
      - report=recovery
      - "report.seeds=${study.seeds}"
      - "report.num_scenarios=${study.num_scenarios}"
      - "report.root=${study.root}/recovery"
      - "report.max_windows=${study.max_windows}"
      - "report.synth=${study.pool}"
      - "report.prep=${study.prep}"
      - report.cmp.train=true
      - "out=${study.root}/eval/recovery"
  # the closed loop's CMP rows from the same starts (the planted driver again as reference)
  - name: closed loop cmp
    run: evaluate
    args:
      - report=closed_loop
      - "report.weights=${study.root}/irl/weights.json"
      - "data.root=${study.root}/recovery/seed_{first_seed}"
      - "${study.data}"
      - "report.scenarios=${study.closed_loop_scenarios}"
      - "report.networks.cmp=${study.early}"      # a step once, not per seed: {seed} is the first
      - "report.networks.noncond=${study.none}"
      - "report.drivers=[cmp + learned cost,noncond + learned cost]"
      - report.rankers=[]    # none of them drives here: none is fitted
      - report.animate=[]
      - "out=${study.root}/closed_loop_cmp"
  - name: report
    run: module
    args: [cpbp.evaluation.power, "${study.root}"]
    stdout: "${study.root}/report.stdout"
