# A world where the others' reaction decides the AV's choice: straight roads and merges in
# dense traffic, a slow heavy vehicle ahead of the AV in its lane in every scene (the AV must
# brake, with followers close behind, or change lanes in front of others), drivers who differ
# (accepted gap, politeness, anticipation, +-50 %) and 40 % who never let anybody in and close
# the gap instead; choices at temperature 0.25 (sharper than the default 0.5). 240 scenarios
# give about 1 000 decision windows. What the reaction headroom (`womd-prep interaction`) is
# measured on; the world is made once.
synth:
  - out=outputs/synth_reactive/world
  - num_scenarios=240
  - duration_s=20
  - seed=1
  - scenarios_per_shard=10
  - layouts=[straight,merge]
  - traffic.vehicle_spacing_m=18
  - traffic.spawn_rate_per_s=0.25
  - traffic.slow_leader_share=1.0
  - rules.driver_spread=0.5
  - rules.closing_share=0.4
  - temperature=0.25
  - executor=process
  - executor.workers=2
stages: [windows, maps, cache]
overrides:
  - input=outputs/synth_reactive/world
  - out=outputs/synth_reactive
  - executor=process
  - executor.workers=2
