# The paper's evaluation at statistical power (issue 28) where no network needs training:
# per seed a world of num_scenarios (20 s each), prepared with half of its scenarios in the
# test split, the planted cost recovered (stages a and b), and planning on the test
# decision windows with every ranker, the planted cost as the ceiling, over logged futures
# (oracle) and CTRV predictions. A 20 s scenario gives about 2.6 IRL-eligible decision
# windows, so 1 000 a seed give about 1 150 test decision windows (a top-3 interval of about
# +-3 points) and as many to fit seven weights on.
#   python study.py study=power [study.num_scenarios=...] [study.seeds=[1,2,3]]
root: outputs/power
seeds: [1, 2, 3]
num_scenarios: 1000
max_windows: 100000      # every decision window is fitted and scored
closed_loop_scenarios: 50   # per layout: 200 closed-loop starts
pool: ["executor=process"]
# the test split as large as the fit's: seven weights need far fewer than 1 000 windows
prep: ["executor=process", "split.fractions.train=0.5", "split.fractions.test=0.5"]
data: ["data.prepare=null"]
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
      - "report.rankers=[planted,maxent,maxmargin,manual,idm_mobil,nn_classifier,nn_regressor]"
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
  - name: report
    run: module
    args: [cpbp.evaluation.power, "${study.root}"]
    stdout: "${study.root}/report.stdout"
