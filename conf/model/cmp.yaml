# Stage 1: the CMP network (the fusion is its own group). The architecture is the paper's; the
# width and learning rate are sized for a 2-core CPU (experiment=paper: D 256, 8 heads,
# feed-forward 1024, lr 2e-4). Its horizon and routes are the cache's (layout.json).
name: cmp
task:                # what train.py runs with this model
  _target_: cpbp.tasks.train_network
dim: 64
modes: 3
heads: 4
ff: 256
dropout: 0.1
map_tokens: points   # points: each agent attends over route waypoints and crosswalk points
                     # (as DIPP's Agent2Map); pooled: one max-pooled token per route/crosswalk
route_stride: 5      # map_tokens=points: every 5th waypoint (5 m apart) is a token
plan_frame: agent    # agent: the plan as each agent sees it (relative to its pose and to its
                     # constant-velocity extrapolation); av: the paper's AV-frame encoding
plan_stride: 5       # plan_frame=agent: one plan token every 5 future steps (0.5 s)
plan_offset: true    # the plan adds a zero-started offset to the plan-blind decoding;
                     # false: the conditioned encoding is decoded directly (the paper's drawing)
decoder: route       # route: speed and lateral offset along each agent's candidate routes,
                     # zero output = constant speed along the route; displacement: AV-frame
                     # displacements from constant velocity (the paper's decoder)
prior: acceleration  # decoder=route, the zero output: acceleration, the agent's recent
                     # acceleration decaying along the route; constant_speed along it
interaction: relative  # relative: agent-agent attention reads each pair's relative pose;
                     # absolute: a Transformer over AV-frame agent tokens (the paper's)
agent_frame_history: true  # each agent's history also in its own frame
mode_scores: agent   # agent: each agent trains and scores its own best mode, joint mode j is
                     # every agent's j-th most likely; joint: one best mode and one score per
                     # window, shared by its agents (the paper's)
route_weight: 1.0    # decoder=route: weight of the route scores' cross-entropy
displacement_weight: 1.0  # weight of the best mode's mean distance to the truth (metres)
                     # beside its NLL: with the NLL alone, agents given a wide scale early
                     # pull their mean little, and the prior's accuracy is lost first
paired_weight: 5.0   # weight of the paired-difference loss on counterfactual pairs
                     # (data.counterfactual_training=true); 0: off
plan_lr_scale: 10.0  # the plan path (plan encoder, influence, reaction head) learns at 10 x lr
lr: 1.0e-3
lr_step_epochs: 5
lr_gamma: 0.5
