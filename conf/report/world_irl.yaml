# Max-ent IRL on a synthetic world's own decision records, against its planted weights
# (stage a of report=recovery, on one world).
kind: world_irl
world: ???          # a womd-prep synth output folder (world.json, av_decisions.parquet)
ranker: maxent      # a conf/ranker/ cost
