# Stage 2: the planning cost. The `ranker` is fitted on the features of the train split's
# irl_eligible decision windows (data.decisions), computed once against the `prediction`
# model's futures, and scored on the test split (cpbp/planning/run.py). Optimiser settings
# are the ranker's.
name: irl
task:                # what train.py runs with this model
  _target_: cpbp.tasks.learn_cost
max_windows: 2000   # IRL windows and test windows scored
test_filter: irl_eligible   # or all: the test windows scored
