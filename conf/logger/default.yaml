# Lightning loggers of `train.py model=cmp`: each entry a _target_, made with save_dir = the
# run folder. Turn one off with null or false (logger.tensorboard=false); add one with
# +logger.NAME={_target_:...}.
csv:
  _target_: lightning.pytorch.loggers.CSVLogger
  name: csv
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  name: tensorboard
