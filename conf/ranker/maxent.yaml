# Maximum-entropy IRL of the linear cost, fitted to convergence. The paper's optimiser
# (ranker=maxent_paper: 500 Adam steps at lr 1e-2 from w = 1, weight decay 1e-2) stops
# short and shrinks the weights at this project's data sizes: on 400 decisions of a
# 100-scenario world (seed 1) it reaches cosine 0.938 to the planted weights, this one 0.988.
_target_: cpbp.planning.rankers.MaxEntCost
steps: 2000
batch_size: 64
lr: 5.0e-2
decay_every: 400   # lr x 0.9 every this many steps
weight_decay: 0.0
seed: 0
