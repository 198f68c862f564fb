# @package _global_
# The paper's network and training budget: D 256, 8 heads, feed-forward 1024, batch 32,
# 30 epochs, Adam 2e-4 halved every 5 epochs (the default is sized for a 2-core CPU).
data:
  batch_size: 32
model:
  dim: 256
  heads: 8
  ff: 1024
  lr: 2.0e-4
trainer:
  max_epochs: 30
