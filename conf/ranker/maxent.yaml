# Maximum-entropy IRL of the linear cost, the paper's optimiser settings.
_target_: cpbp.planning.rankers.MaxEntCost
steps: 500
batch_size: 64
lr: 1.0e-2
weight_decay: 1.0e-2
seed: 0
