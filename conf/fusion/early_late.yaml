# Both early and late fusion.
_target_: cpbp.models.fusion.EarlyLateFusion
_partial_: true
