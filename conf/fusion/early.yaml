# The plan influence is added to the query of the agent-map module (the paper's best).
_target_: cpbp.models.fusion.EarlyFusion
_partial_: true
