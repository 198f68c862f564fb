# womd-prep stage jobs. Override any key on the command line: `womd-prep stage=windows
# input=... out=... windows.stride=5 executor=process executor.workers=2`.
defaults:
  - executor: sequential
  - windows: default    # the window contract (conf/windows/default.yaml)
  - _self_

stage: windows        # windows | maps | cache | card; a job (jobs/NAME.yaml) names a chain
input: ???            # a file, directory, glob or list of them; local paths or URIs
out: ???              # output root, a folder or a bucket prefix (s3://b/p, gs://b/p);
                      # tables go under <out>/<table>/split=<split>/
tables: null          # stage=cache / card only: read the tables from here (a bucket), not out
layout: auto          # auto | scenario | tf_example
force: false          # redo every shard even if the manifest says it is done
verify: false         # a rerun also checks done shards' output checksums (sizes: always)
max_error_share: 0.05 # exit non-zero when more than this share of records is bad
max_record_bytes: 67108864
memory_budget_gb: null  # refuse settings whose arrays would need more (null: half this machine)
progress: true

maps:
  routes:
    length_m: 100.0          # routes stretch this far ahead of the agent
    spacing_m: 1.0           # waypoint spacing
    max_routes: 4            # R routes per agent (own lanes, then left/right neighbours)
    max_start_lanes: 2       # lanes the agent's pose may match (overlaps at junctions)
    vehicle_distance_m: 3.0  # pose-to-lane tolerance for vehicles
    cyclist_distance_m: 4.0
    heading_tolerance_rad: 0.7853981633974483
    max_expansions: 256      # bound on the lane-graph walk per start lane
  max_crosswalks: 3          # C crosswalks per agent
  crosswalk_points: 16       # Q points per resampled crosswalk polygon
  crosswalk_distance_m: 40.0
  crosswalk_behind_m: 5.0
  lane_change_horizon_m: 0.0  # a neighbour lane beside the AV now (m ahead it may begin)
  lane_half_width_m: 1.85     # the AV's future must stay on its routes' surface: half the
                              # lanes' width from boundary lines, this where none recorded,
  junction_offset_m: 3.5      # and there up to this far sideways inside the road edges
  stop_point_radius_m: 2.0
  irl_min_speed_mps: 3.0             # IRL drops windows where the AV is slower
  irl_keep_no_lane_change_share: 0.5 # ...and keeps this share of those without lane change

split:
  # Fractions by a deterministic hash of the scenario id, in this order.
  fractions: {train: 0.8, test: 0.2}

card:
  dataset: dataset        # the card is <dir>/<dataset>/<dataset>.md with its PNGs
  dir: ${out}/data_cards

parquet:
  compression: zstd
  compression_level: 3
  row_group_size: 256
