# The default callbacks and early stopping: callbacks=early_stopping
# [callbacks.early_stopping.patience=N] stops after N epochs without a better val/ade.
defaults:
  - default
  - _self_

early_stopping:
  _target_: lightning.pytorch.callbacks.EarlyStopping
  monitor: val/ade
  mode: min
  patience: 3
