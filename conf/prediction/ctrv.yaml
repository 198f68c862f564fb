# Constant turn rate and velocity from the last two history steps.
_target_: cpbp.planning.predictors.CTRVPredictor
