# A dense interactive synthetic world for training the CMP network on a CPU: the embedded
# default of `python train.py model=cmp` (conf/data/synth_interactive.yaml). 50 scenarios
# of 20 s with twice the default traffic, so that many agents react to the AV, and their
# futures under plans the AV did not take (counterfactuals.parquet) to train on in pairs.
# The world is made once; a rerun finds it and only redoes what is missing. No card stage:
# a first training run should not write into the repository's data_cards/.
synth:
  - out=outputs/synth_interactive/world
  - num_scenarios=50
  - duration_s=20
  - seed=1
  - scenarios_per_shard=5
  - traffic.vehicle_spacing_m=18
  - traffic.spawn_rate_per_s=0.25
  - executor=process
  - executor.workers=2
stages: [windows, maps, cache]
overrides:
  - input=outputs/synth_interactive/world
  - out=outputs/synth_interactive
  - executor=process
  - executor.workers=2
