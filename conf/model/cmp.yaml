# The CMP network with the paper's defaults.
name: cmp
dim: 256
modes: 3
heads: 8
ff: 1024
dropout: 0.1
history_steps: 20
future_steps: 50
lr: 2.0e-4
lr_step_epochs: 5
lr_gamma: 0.5
