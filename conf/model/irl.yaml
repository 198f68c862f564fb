# Max-ent IRL of the planning cost (cpbp/planning/irl.py) on features computed once per
# window against the `prediction` model's futures; `cost` picks the objective.
name: irl
steps: 500
batch_size: 64
lr: 1.0e-2
weight_decay: 1.0e-2
max_windows: 2000   # IRL and test windows scored (features are computed once, then cached)
