# Model-based baseline: IDM behind each lane's leader for the speed, MOBIL for the lane.
_target_: cpbp.planning.rankers.IdmMobil
threshold: 1.0     # m/s of speed gain that justifies a lane change
safe_decel: 3.0    # the new follower must not brake harder than this (m/s^2)
