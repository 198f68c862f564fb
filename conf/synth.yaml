# womd-prep synth: a synthetic WOMD world (TFRecord shards of Scenario protos).
# `womd-prep synth out=DIR num_scenarios=N duration_s=20 seed=S [key=value...]`
defaults:
  - executor: sequential
  - windows: default         # the windows the world is made for (conf/windows/default.yaml):
  - _self_                   # its AV first decides at step windows.history_steps - 1, checks
                             # its plan every windows.stride steps (redrawing if it would now
                             # collide), observes the windows.num_agents nearest agents within
                             # windows.max_distance_m and plans windows.future_steps ahead

out: ???
num_scenarios: 16
duration_s: 20.0           # 20 s: 199 steps, current index 0 (training_20s); 9.1 s: 91 steps, current 10
seed: 0
scenarios_per_shard: 8
layouts: [straight, curved, intersection, merge]   # scenario i uses layouts[i % len]
force: false
progress: true
memory_budget_gb: null     # refuse a world whose rows would need more (null: half this machine)

replan_s: 5.0              # the AV commits to each draw this long; 5 s (the windows' future): a decision
                           # window's logged future is its choice; 1.0: receding horizon
counterfactuals: 5         # per decision window, the rollouts under this many other proposals
                           # (and the chosen one) go to counterfactuals.parquet
temperature: 0.5           # choice noise: P ~ exp(-w.f / temperature); 0 = always the cheapest
                           # (at 1.0 the chosen proposal has P ~ 0.1: IRL needs far more decisions)
weights: {}                # the planted linear cost: each feature's planted_weight in the
                           # registry (womd_tools/behaviour/features.py); +weights.safety=2
                           # overrides one

proposals:                 # the Frenet behaviour generator the planner uses too
  num_speeds: 10
  min_speed_mps: 0.0

traffic:
  vehicle_spacing_m: 35.0      # mean gap between vehicles placed along a lane at the start
  spawn_rate_per_s: 0.12       # arrivals per entry lane
  pedestrian_rate_per_s: 0.08  # per crosswalk
  cyclists: 1
  view_radius_m: 90.0          # agents farther from the AV are not observed (invalid)
  occlusion_share: 0.15        # agents that drop out of view once for 0.3-1.5 s
  slow_leader_share: 0.0       # scenes with a slow heavy vehicle 20-40 m ahead of the AV in its lane

rules:
  gap_s: 3.0              # yielding vehicles wait while priority traffic is due this much sooner
  amber_decel: 3.0
  crosswalk_radius_m: 3.5
  crosswalk_anticipation_s: 4.0
  yield_decel: 4.0
  pedestrian_gap_s: 3.0        # pedestrians wait at the kerb while a vehicle (the AV too) is due this soon
  pedestrian_max_wait_s: 6.0   # and after waiting this long go when every vehicle coming can stop
  politeness: 0.3
  change_threshold: 0.4
  safe_decel: 3.0
  cut_in_anticipation_s: 1.5   # followers yield to a vehicle cutting in this long before it is in their lane
  driver_spread: 0.0     # each driver's gap_s, politeness, cut_in_anticipation_s within +-this share of the above
  closing_share: 0.0     # this share of the vehicles never let anybody in: they close the gap instead
