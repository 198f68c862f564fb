# The window contract: what a window holds, declared once. The prep job cuts its windows
# with it; a synthetic world is made for it (its AV first decides at step history_steps - 1,
# checks its plan every stride steps, observes the num_agents nearest agents within
# max_distance_m and plans future_steps ahead); the network's horizon and the planner's
# proposals follow the cache it made (layout.json). Override as windows.KEY=VALUE.
history_steps: 20   # T_h, including the current step
future_steps: 50    # T_f
stride: 10          # steps between consecutive current steps
num_agents: 10      # N nearest other agents (the AV is always slot 0)
agent_types: [vehicle, pedestrian, cyclist]
max_distance_m: 100.0
drop_implausible: false  # leave agents beyond physical bounds out of the slots (flags: always)
