# Distributed data parallel: one process per device. On CPU the processes talk gloo, on
# GPUs nccl; `num_nodes` > 1 runs across machines (launch one copy of the command per node
# with MASTER_ADDR, MASTER_PORT and NODE_RANK set, or under SLURM / torchrun).
accelerator: cpu
devices: 2
num_nodes: 1
# A batch without pedestrians or cyclists leaves their history encoder unused.
strategy: ddp_find_unused_parameters_true
max_epochs: 30
gradient_clip_val: 5.0
log_every_n_steps: 10
deterministic: true
use_distributed_sampler: false  # the DataModule gives each rank its own share of windows
