# The default callbacks and early stopping: callbacks=early_stopping
# [callbacks.early_stopping.patience=N] stops after N epochs without a better val/min_ade.
defaults:
  - default
  - _self_

early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/min_ade
  mode: min
  patience: 3
