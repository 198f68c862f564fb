# Max-ent IRL on a synthetic world's own decision records, against its planted weights
# (stage a of report=recovery, on one world).
_target_: cpbp.evaluation.world_irl.world_irl_report   # the report: a function of the composed config
world: ???          # a womd-prep synth output folder (world.json, av_decisions.parquet)
ranker: maxent      # a conf/ranker/ cost
