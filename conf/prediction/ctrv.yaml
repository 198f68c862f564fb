# Constant turn rate and velocity from the last two history steps.
name: ctrv
checkpoint: null
