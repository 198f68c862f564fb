# The logged futures: what the agents did under the plan the AV took (an upper bound).
_target_: cpbp.planning.predictors.LoggedFuturePredictor
