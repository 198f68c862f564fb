# Maximum-entropy IRL with the paper's optimiser settings (Adam, lr 1e-2 decayed by 0.9
# every 50 steps, weight decay 1e-2, batch 64, 500 steps). See maxent.yaml for why the
# default fits longer.
_target_: cpbp.planning.rankers.MaxEntCost
steps: 500
batch_size: 64
lr: 1.0e-2
decay_every: 50
weight_decay: 1.0e-2
seed: 0
