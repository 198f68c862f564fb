# A small synthetic world (womd-prep synth) through every prep stage: the embedded default
# that needs no WOMD data. The world is made once; a rerun finds it and only redoes what
# is missing.
synth:
  - out=outputs/synth_small/world
  - num_scenarios=8
  - duration_s=20
  - seed=0
  - scenarios_per_shard=4
stages: [windows, maps, cache, card]
overrides:
  - input=outputs/synth_small/world
  - out=outputs/synth_small
  - card.dataset=synth_small
  # the card goes to <out>/data_cards; `make cards` refreshes the committed copy in data_cards/
