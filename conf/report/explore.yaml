# The planning explorer: one planning step of one cached window as an HTML page
# (<out>/plan_explorer.html): proposals by probability, the predictions under each,
# and every proposal's cost as feature x weight.
_target_: cpbp.evaluation.explore.explore_report   # the report: a function of the composed config
weights: ???        # weights.json of `train.py model=irl` (feature -> weight)
prediction: ctrv    # conf/prediction/NAME.yaml: cmp, noncond (with checkpoint), ctrv, oracle
checkpoint: null    # the CMP checkpoint for prediction=cmp or noncond
split: test
window: 0           # the window's row in the split's cache
