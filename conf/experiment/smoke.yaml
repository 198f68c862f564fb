# @package _global_
# A tiny network and a few batches on the small world: checks that everything is wired, in
# seconds.
defaults:
  - override /data: synth_small

data:
  batch_size: 8
model:
  dim: 32
  heads: 4
  ff: 64
trainer:
  max_epochs: 1
  log_every_n_steps: 1
  limit_train_batches: 3
  limit_val_batches: 2
  limit_test_batches: 2
