seed: 0
out: docs/closed_loop
data:
  root: outputs/sample
  config_hash: null
  prepare: job=sample
  batch_size: 32
  num_workers: 0
  val_fraction: 0.0
  decisions: null
  counterfactuals: null
  counterfactual_training: false
report:
  _target_: cpbp.closed_loop.report.closed_loop_report
  world: logs
  weights: outputs/train/demo_irl/weights.json
  networks:
    cmp: null
    noncond: null
  drivers: null
  rankers:
  - maxent
  - maxmargin
  - manual
  - idm_mobil
  - nn_classifier
  - nn_regressor
  fit_data: synth_small
  fit_windows: 400
  duration_s: 8.0
  replan_s: 1.0
  workers: 2
  seed: 5
  world_settings: null
  layouts:
  - straight
  - curved
  - intersection
  - merge
  scenarios: 3
  start_steps:
  - 19
  animate:
  - intersection
  split: test
  max_starts: 200
  agents:
  - log
  - idm
