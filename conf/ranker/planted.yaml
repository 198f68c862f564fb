# The synthetic world's planted cost (womd_tools/behaviour/features.py's planted weights):
# the ceiling row of a planning report on a synthetic world, what the world's AV drew from
# (its draws are noisy: temperature 0.5). +ranker.weights.safety=2 for a world made with
# other synth weights.
_target_: cpbp.planning.rankers.PlantedCost
weights: {}
