# A cost set by hand, no learning, as an engineer would tune it before any data: each
# feature's manual_weight in the registry (womd_tools/behaviour/features.py, with the
# reasoning); +ranker.weights.safety=10 overrides one.
_target_: cpbp.planning.rankers.ManualCost
weights: {}
