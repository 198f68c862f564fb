# The embedded default for training: a dense interactive synthetic world
# (jobs/synth_interactive.yaml, 50 scenarios), made on first use, trained on with its
# counterfactual pairs so that the network learns how agents react to the plan.
root: outputs/synth_interactive
config_hash: null
prepare: job=synth_interactive
batch_size: 32
num_workers: 0
val_fraction: 0.2               # 10 scenarios: enough of the AV's followers to measure the response on
decisions: ${.root}/world/av_decisions.parquet
counterfactuals: ${.root}/world/counterfactuals.parquet
counterfactual_training: true   # train also on each training decision window under two of its plans
