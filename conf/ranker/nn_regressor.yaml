# Learned baseline: an MLP regresses the label's target speed and classifies its lane.
_target_: cpbp.planning.rankers.NNRegressor
steps: 500
seed: 0
