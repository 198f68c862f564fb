# Stage 1: the CMP network with the paper's defaults (the fusion is its own group).
name: cmp
dim: 256
modes: 3
heads: 8
ff: 1024
dropout: 0.1
future_steps: 50     # T_f; checked against the cache's layout.json when training starts
map_tokens: points   # points: each agent attends over route waypoints and crosswalk points
                     # (as DIPP's Agent2Map); pooled: one max-pooled token per route/crosswalk
route_stride: 5      # map_tokens=points: every 5th waypoint (5 m apart) is a token
lr: 2.0e-4
lr_step_epochs: 5
lr_gamma: 0.5
early_stopping_patience: null   # stop after this many epochs without a better val/min_ade; null: off
