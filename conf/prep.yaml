# womd-prep stage jobs. Override any key on the command line: `womd-prep stage=windows
# input=... out=... windows.stride=5 executor=process executor.workers=2`.
defaults:
  - executor: sequential
  - _self_

stage: windows        # the stage to run; a job (job=NAME, jobs/NAME.yaml) names a chain
input: ???            # a file, directory, glob or list of them; local paths or URIs
out: ???              # output root; tables go under <out>/<table>/split=<split>/
layout: auto          # auto | scenario | tf_example
force: false          # redo every shard even if the manifest says it is done
max_error_share: 0.05 # exit non-zero when more than this share of records is bad
max_record_bytes: 67108864
progress: true

windows:
  history_steps: 20   # T_h, including the current step
  future_steps: 50    # T_f
  stride: 10          # steps between consecutive current steps
  num_agents: 10      # N nearest other agents (the AV is always slot 0)
  agent_types: [vehicle, pedestrian, cyclist]
  max_distance_m: 100.0

split:
  # Fractions by a deterministic hash of the scenario id, in this order.
  fractions: {train: 0.8, test: 0.2}

parquet:
  compression: zstd
  compression_level: 3
  row_group_size: 256
