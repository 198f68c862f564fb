accelerator: cpu
devices: 1
strategy: auto
max_epochs: 30
gradient_clip_val: 5.0
log_every_n_steps: 10
deterministic: true
