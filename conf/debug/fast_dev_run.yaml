# @package _global_
# One batch of train, val and test; no checkpoints or logs written.
trainer:
  fast_dev_run: true
