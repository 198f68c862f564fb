# The cache of the embedded synthetic world (jobs/synth_small.yaml). Made on first use.
root: outputs/synth_small     # a womd-prep output folder holding cache/<config_hash>/
config_hash: null             # which cache, when the folder holds several
prepare: job=synth_small      # the womd-prep job that makes the cache when it is missing
batch_size: 32
num_workers: 0
val_fraction: 0.1
decisions: ${.root}/world/av_decisions.parquet   # the world's AV decision steps: IRL and planning use those windows
counterfactuals: ${.root}/world/counterfactuals.parquet   # futures under plans not taken (evaluate.py report=prediction)
counterfactual_training: false   # true: train also on each training window's counterfactual plans and futures
