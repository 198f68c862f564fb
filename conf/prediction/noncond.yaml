# A non-conditional CMP network: one prediction for every proposal.
_target_: cpbp.planning.predictors.CMPPredictor
checkpoint: ???       # a CMP checkpoint trained with fusion=none
conditional: false    # refuses a plan-conditioned checkpoint
