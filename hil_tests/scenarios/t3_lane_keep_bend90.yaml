# Paper Test 3 (sec. 5.3): lane keeping on a challenging course, a 90 deg bend of R = 50 m,
# about 250 m in all, "as quickly as it can" with v <= 25 m/s and ay <= 0.5 g.
# Paper: ~13 m/s in the bend, ay max 0.49 g, yaw rate max ~18 deg/s, ax in [-2, 1.5] m/s^2.
name: t3_lane_keep_bend90
description: lane keeping through a 90 deg bend, R = 50 m (paper Test 3)
map: ../../ecu/calib/data/maps/t3_bend90.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 13.5
host: {station_m: 5.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 4.9
checks:
  tactical_sequence: [LANE_KEEP]
  max_speed_mps: {max: 25.5}       # paper: v <= 25 m/s (0.5 m/s: the ECU's speed tolerance)
  max_abs_ay_mps2: {max: 4.9}      # paper: ay <= 0.5 g
  max_abs_yaw_rate_dps: {max: 18.0}  # paper: yaw rate max ~18 deg/s
  ax_min_mps2: {min: -2.0}         # paper: ax in [-2, 1.5] m/s^2
  ax_max_mps2: {max: 1.5}
  jerk_lat_max_mps3: {max: 5.0}    # ISO 11270 / UN R79: 5 m/s^3, the ECU's own monitor limit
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
    ax_min_mps2: {cause: "speed plans infeasible for 0.2-0.3 s at bend entry: the host brakes at the emergency rate", issue: 16}
    ax_max_mps2: {cause: "the plan accelerates at its 1.5 m/s^2 comfort limit and the plant's upshift adds a peak on top", issue: 16}
    lane_deviation_max_m: {cause: "the path QP's out-in-out line uses the lane (-0.66 m at the bend entry, +0.40 m at the apex), then the S-bend at the exit (-0.76 / +0.76 m, counter-steer): the controller lags the plan and each plan restarts at the host", issue: 19}
