# Structured max-margin IRL: the human proposal cheaper than every other by a margin that
# grows with the other's end-point distance to the human end point; L2 by weight decay.
_target_: cpbp.planning.rankers.MaxMarginCost
steps: 500
batch_size: 64
lr: 1.0e-2
weight_decay: 1.0e-2
seed: 0
margin_scale_m: 5.0   # a proposal ending this far from the human end point owes a margin of 1
