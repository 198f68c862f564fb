seed: 0
out: docs/closed_loop
data:
  root: outputs/synth_small
  config_hash: null
  prepare: job=synth_small
  batch_size: 32
  num_workers: 0
  val_fraction: 0.1
  decisions: ${.root}/world/av_decisions.parquet
  counterfactuals: ${.root}/world/counterfactuals.parquet
  counterfactual_training: false
report:
  kind: closed_loop
  seed: 5
  layouts:
  - straight
  - curved
  - intersection
  - merge
  scenarios: 25
  start_steps:
  - 19
  - 69
  duration_s: 8.0
  replan_s: 1.0
  weights: outputs/train/demo_irl/weights.json
  checkpoint: null
  workers: 2
  animate:
  - straight
  - curved
  - intersection
  - merge
