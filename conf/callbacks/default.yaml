# Lightning callbacks of `train.py model=cmp`: each entry a _target_; a relative dirpath lies
# in the run folder. Turn one off with null or false (callbacks.reactivity=null).
best_checkpoint:      # checkpoints/best.ckpt: the lowest val/ade (the most likely mode's)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: checkpoints
  filename: best
  monitor: val/ade
  mode: min
  save_top_k: 1
  enable_version_counter: false
# checkpoints/last.ckpt: the state after every epoch (a callback with a monitor writes
# last.ckpt only when its top-k file changes, hence two)
last_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: checkpoints
  filename: last
  save_top_k: 1
  enable_version_counter: false
learning_rate:        # dropped when every logger is off (it needs one)
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: epoch
reactivity:           # ADE beside its baselines, the response to the plan, logged this often
  _target_: cpbp.training.reactivity.ReactivityMonitor
  every_n_steps: 100
