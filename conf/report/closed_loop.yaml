# The closed-loop table: drivers from the same starts, in the reactive synthetic world or on
# the logged scenes of a prepared folder (cpbp/closed_loop/report.py):
#   python evaluate.py report=closed_loop report.weights=WEIGHTS_JSON [report.networks.cmp=CKPT]
#   python evaluate.py report=closed_loop report.world=logs data=sample report.fit_data=synth_small report.weights=...
# Every driver builds its windows with the settings of data's cache (its layout.json).
_target_: cpbp.closed_loop.report.closed_loop_report   # the report: a function of the composed config
world: synthetic         # synthetic | logs (the windows of data's prepared folder)
weights: ???             # weights.json of `train.py model=irl`: the learned cost
networks:                # CMP checkpoints, each adds the planner with its predictions
  cmp: null              # plan-conditioned (fusion=early, ...): "cmp + learned cost"
  noncond: null          # fusion=none: "noncond + learned cost"
drivers: null            # the drivers to run, by name (null: every one); the reference always runs
# every ranker (conf/ranker/NAME.yaml) drives too, with the oracle, fitted on the IRL
# windows of fit_data's cache (a conf/data option; null: data) as report=planning fits them
rankers: [maxent, maxmargin, manual, idm_mobil, nn_classifier, nn_regressor]
fit_data: null
fit_windows: 400         # IRL windows the rankers are fitted on, at most
duration_s: 8.0          # driven per run, replanning every replan_s (logs: cut where the log ends)
replan_s: 1.0
workers: 2               # starts run in this many processes
# world=synthetic
seed: 5                  # the world's seed (womd-prep synth seed=)
world_settings: null     # the world's settings by WorldConfig's names (womd_tools/synth/config.py),
                         # e.g. {temperature:0.25,slow_leader_share:1.0,rules:{closing_share:0.4}}; null: the default world
layouts: [straight, curved, intersection, merge]
scenarios: 3             # scenarios per layout (indices 0..N-1)
start_steps: [19]        # the steps the driver takes over at (19 + k x 10, at most 99)
animate: [intersection]  # layouts whose first start is drawn as a GIF, planted vs planner
# world=logs
split: test              # the prepared folder's windows of this split are the starts
max_starts: 200          # at most this many, in scenario and step order
agents: [log, idm]       # a table each: log, replayed from the log (they drive into an AV
                         # that brakes); idm, IDM along their logged paths
