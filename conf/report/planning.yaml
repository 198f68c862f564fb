# The planning report: every ranker with every prediction model (Figs. 7-9 of the paper).
# Each name is a file of conf/prediction/ or conf/ranker/; a CMP prediction whose network
# is null here is left out.
_target_: cpbp.evaluation.planning.planning_report   # the report: a function of the composed config
predictions: [cmp, noncond, ctrv, oracle, world]   # world: left out unless the world stores every rollout
rankers: [maxent, maxmargin, manual, idm_mobil, nn_classifier, nn_regressor]
networks:
  cmp: null         # an early-fusion CMP checkpoint
  noncond: null     # a fusion=none CMP checkpoint
max_windows: 400    # IRL windows and test windows scored
test_filter: irl_eligible   # test windows filtered like the IRL ones (the paper); or all
pictures: 3         # test windows drawn with their scored proposals
