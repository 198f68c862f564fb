# Prediction metrics of CMP checkpoints beside the physics baselines: the most likely
# mode's ADE / FDE, joint and marginal minADE / minFDE (Fig. 4 of the paper), miss rate,
# the modes' spread and calibration, the response to the plan.
_target_: cpbp.evaluation.prediction.prediction_report   # the report: a function of the composed config
checkpoints: ???    # a list of CMP checkpoints; each one's fusion is read from it
split: test         # test | val
batch_size: 32
group_by: fusion    # fusion: checkpoints of one fusion are seeds of one row; run: one row per
                    # run folder name without its -seedN suffix (variants of one fusion apart)
pictures: true      # with counterfactual truth: conditioning.png, the most reactive test window
                    # under its slowest and fastest plan, each group's first network
baselines: true     # the physics baselines beside the networks, on the same windows and
                    # metrics: constant velocity, CTRV, and along the own lane constant speed
                    # and the decaying acceleration (the route decoder's prior)
