# A cost set by hand, no learning: every feature weighs the same.
_target_: cpbp.planning.rankers.ManualCost
weights:
  travel_efficiency: 1.0
  max_acceleration: 1.0
  max_jerk: 1.0
  max_lateral_acceleration: 1.0
  headway: 1.0
  lateral_distance: 1.0
  safety: 1.0
