# Max-ent IRL on a synthetic world's own decision records, against its planted weights.
kind: world_irl
world: ???          # a womd-prep synth output folder (world.json, av_decisions.parquet)
steps: 500
weight_decay: 1.0e-2
