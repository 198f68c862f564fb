# The closed-loop table: drivers in the reactive synthetic world from the same starts
# (python evaluate.py report=closed_loop report.weights=... [report.checkpoint=...]).
_target_: cpbp.evaluation.closed_loop_report.closed_loop_report   # the report: a function of the composed config
seed: 5                  # the world's seed (womd-prep synth seed=)
layouts: [straight, curved, intersection, merge]
scenarios: 3             # scenarios per layout (indices 0..N-1)
start_steps: [19]        # the steps the driver takes over at (19 + k x 10, at most 99)
duration_s: 8.0          # driven per run, replanning every replan_s
replan_s: 1.0
weights: ???             # weights.json of `train.py model=irl`: the learned cost
checkpoint: null         # a plan-conditioned CMP checkpoint: adds "cmp + learned cost"
workers: 2               # starts run in this many processes
animate: [intersection]  # layouts whose first start is drawn as a GIF, planted vs planner
