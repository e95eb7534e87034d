# Paper Test 5 (sec. 5.5): overtaking on a 550 m curved road. Obstacle at 15 m/s, 30 m ahead,
# host at 20 m/s, v <= 20 m/s, ay <= 0.4 g. Paper: ~13 m/s while waiting; yaw rate ~6 deg/s,
# ay 0.20 g, ax in [-2.9, 1.2] m/s^2, compute < 25 ms per cycle.
name: t5_overtake_curved
description: overtaking on a 550 m curved road (paper Test 5)
map: ../../ecu/calib/data/maps/t5_curved.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 30
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
traffic:
  - name: obstacle
    gap_m: 30.0
    lane: 0
    speed_mps: 15.0
ecu:
  desired_speed_mps: 20.0
  lateral_accel_max_mps2: 3.92
checks:
  tactical_sequence: [FOLLOW, LANE_CHANGE, LANE_KEEP_PASS, RETURN_BACK, LANE_KEEP]
  max_speed_mps: {max: 20.5}       # paper: v <= 20 m/s (0.5 m/s: the ECU's speed tolerance)
  max_abs_ay_mps2: {max: 1.96}     # paper: ay 0.20 g
  max_abs_yaw_rate_dps: {max: 6.0} # paper: yaw rate ~6 deg/s
  ax_min_mps2: {min: -2.9}         # paper: ax in [-2.9, 1.2] m/s^2
  ax_max_mps2: {max: 1.2}
  jerk_lat_max_mps3: {max: 5.0}    # ISO 11270 / UN R79: 5 m/s^3, the ECU's own monitor limit
  # Side by side in adjacent 3.75 m lanes, each car 1.85 m wide: 1.90 m centre to centre of
  # the gaps; with the host within its 0.3 m lane-keeping tolerance: >= 1.6 m.
  min_clearance_m: {min: 1.6}
  # ISO 15622: the smallest steady-state time gap an ACC may hold is 0.8 s.
  min_time_headway_s: {min: 0.8}
  # Lane keeping (product requirement, issue #15): the host CoG within 0.3 m of the target
  # lane's centre in lane-keeping states on a dry road; the plan is followed: the truth within
  # 0.15 m of a plan made >= 1 s earlier (issue #19).
  lane_deviation_max_m: {max: 0.3}
  plan_tracking_error_max_m: {max: 0.15}
  # One set of limits (DESIGN sec. 9, issue #16): in normal driving the output monitor never
  # clips a command, and the planner never fails on a bundled road (issue #19).
  monitor_interventions: {max: 0}
  planner_failures: {max: 0}
  known_failures:
    max_abs_yaw_rate_dps: {cause: "the lane change on the curve turns quicker than the paper's", issue: 19}
    ax_max_mps2: {cause: "the plans accelerate at their 1.5 m/s^2 comfort limit and the plant's upshifts add a peak", issue: 16}
    lane_deviation_max_m: {cause: "while passing, the host drifts 0.435 m towards the overtaken car's lane", issue: 19}
    plan_tracking_error_max_m: {cause: "the controller lags the plan on the curve", issue: 19}
    min_clearance_m: {cause: "the same drift: 1.44 m to the overtaken car side by side", issue: 19}
