# A cost set by hand, no learning, as an engineer would tune it before any data:
_target_: cpbp.planning.rankers.ManualCost
weights:
  travel_efficiency: 1.0         # make progress: being 1 m/s in 10 below the limit costs 0.1
  max_acceleration: 0.5          # comfort matters, but half as much as progress...
  max_jerk: 0.5                  # ...and jerk is bounded by the generator anyway
  max_lateral_acceleration: 1.0  # lateral discomfort is felt more than longitudinal
  headway: 1.0                   # e^{-HW^2}: near 1 only under ~1 s; keep a time gap
  lateral_distance: 0.5          # someone beside: mildly unpleasant, not dangerous
  safety: 5.0                    # a colliding step outweighs every comfort term
