seed: 0
out: docs/planning
data:
  root: /tmp/exp/rec/seed_1
  config_hash: null
  prepare: job=synth_small
  batch_size: 32
  num_workers: 0
  val_fraction: 0.1
  decisions: ${.root}/world/av_decisions.parquet
report:
  kind: planning
  predictions:
  - cmp
  - noncond
  - ctrv
  - oracle
  rankers:
  - maxent
  - maxmargin
  - manual
  - idm_mobil
  - nn_classifier
  - nn_regressor
  networks:
    cmp: /tmp/exp/rec/seed_1/cmp/checkpoints/best.ckpt
    noncond: null
  max_windows: 400
  test_filter: irl_eligible
  pictures: 3
