# The plan influence is concatenated to each mode's final encoding.
_target_: cpbp.models.fusion.LateFusion
_partial_: true
