# The conditional CMP network's predictions under each proposal (scene encoded once).
_target_: cpbp.planning.predictors.CMPPredictor
checkpoint: ???       # a CMP checkpoint trained with a plan-conditioned fusion (early, ...)
conditional: true     # refuses a fusion=none checkpoint
