# The real WOMD samples (jobs/sample.yaml): both hash into the test split, so this data
# serves evaluation, not training.
root: outputs/sample
config_hash: null
prepare: job=sample
batch_size: 32
num_workers: 0
val_fraction: 0.0
decisions: null               # IRL and planning windows: all (a human decides continuously)
counterfactuals: null         # no counterfactual ground truth for real logs
counterfactual_training: false
