# Staged recovery of the planted cost on synthetic worlds, one per seed
# (cpbp/planning/recovery.py): a. the world's own records, b. the pipeline with logged
# futures, c. the pipeline with a trained early-fusion CMP. Reuses what is already made.
_target_: cpbp.evaluation.recovery.recovery_report   # the report: a function of the composed config
root: outputs/recovery     # per seed: seed_S/{world, windows, maps, cache, cmp}
seeds: [1, 2, 3]
num_scenarios: 200         # 20 s scenes: about 5 AV decisions each
duration_s: 20.0
synth: []                  # more womd-prep synth overrides (executor=process, replan_s=...)
prep: []                   # more womd-prep overrides (executor=process, ...)
ranker: maxent             # a conf/ranker/ cost
max_windows: 5000          # decision windows fitted and scored, each
cmp:
  train: false             # stage c: train an early-fusion CMP per seed (minutes on a CPU)
  overrides:               # train.py overrides for it
    - model.dim=64
    - model.heads=4
    - model.ff=128
    - trainer.max_epochs=8
