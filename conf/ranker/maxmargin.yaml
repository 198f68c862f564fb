# Max-margin IRL: the human proposal cheaper than every other by a margin.
_target_: cpbp.planning.rankers.MaxMarginCost
steps: 500
batch_size: 64
lr: 1.0e-2
weight_decay: 1.0e-2
seed: 0
