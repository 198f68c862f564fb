# A synthetic world's own rollouts of the other agents under every proposal: the reactive
# truth, the ceiling of any conditional prediction. The world must store one under every
# valid proposal (womd-prep synth counterfactuals=29). Both paths come from the data option
# (report=planning fills them from its own).
_target_: cpbp.planning.predictors.WorldRolloutPredictor
counterfactuals: ${data.counterfactuals}   # the world's counterfactuals.parquet
prep_root: ${data.root}                    # the prepared folder (its windows table maps agents to slots)
