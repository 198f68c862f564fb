# Non-conditional prediction: the network never sees the AV plan.
_target_: cpbp.models.fusion.NoFusion
_partial_: true
