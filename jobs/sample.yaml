# The two real WOMD sample records (Scenario and tf.Example layouts) through every prep
# stage. Set WOMD_SAMPLES_DIR if they are not in ../shared/womd_samples.
stages: [windows, maps, cache, card]
overrides:
  - input=[${oc.env:WOMD_SAMPLES_DIR,../shared/womd_samples}/motion_data_one_scenario.tfrecord,${oc.env:WOMD_SAMPLES_DIR,../shared/womd_samples}/motion_data_one_example.tfrecord]
  - out=outputs/sample
  - card.dataset=womd_samples
  # the card goes to <out>/data_cards; `make cards` refreshes the committed copy in data_cards/
