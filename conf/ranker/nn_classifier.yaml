# Learned baseline: an MLP scores every proposal (cross-entropy against the label).
_target_: cpbp.planning.rankers.NNClassifier
steps: 500
seed: 0
