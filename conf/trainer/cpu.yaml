accelerator: cpu
devices: 1
strategy: auto
max_epochs: 8        # the CPU schedule: ~5 min on the embedded world; experiment=paper: 30
gradient_clip_val: 5.0
log_every_n_steps: 10
deterministic: true
