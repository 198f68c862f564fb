# @package _global_
# The paper's training budget: batch 32, 30 epochs, Adam 2e-4 halved every 5 epochs.
data:
  batch_size: 32
model:
  dim: 256
  heads: 8
  ff: 1024
trainer:
  max_epochs: 30
