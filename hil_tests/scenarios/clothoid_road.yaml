# Lane keeping on a long road of clothoids and arcs (R 60-400 m) at up to 25 m/s, ay <= 0.4 g.
name: clothoid_road
description: lane keeping on a 1.8 km road of clothoids and arcs
map: ../../ecu/calib/data/maps/clothoid_loop.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 70
host: {station_m: 5.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 3.92
checks:
  tactical_sequence: [LANE_KEEP]
  max_speed_mps: {max: 25.5}       # the scenario's 25 m/s (0.5 m/s: the ECU's speed tolerance)
  max_abs_ay_mps2: {max: 3.92}     # the ECU's limit in this scenario (0.4 g)
  jerk_lat_max_mps3: {max: 5.0}    # ISO 11270 / UN R79: 5 m/s^3, the ECU's own monitor limit
  lane_deviation_max_m: {max: 0.3}         # issue #15: <= 0.3 m in lane keeping
  plan_tracking_error_max_m: {max: 0.15}   # issue #19: within 0.15 m of a plan >= 1 s old
  monitor_interventions: {max: 0}          # DESIGN sec. 9, issue #16: the monitor never clips
  planner_failures: {max: 0}               # issue #19: no planner failure on a bundled road
  known_failures:
    lane_deviation_max_m: {cause: "the plans drift to the outside in the arcs (each plan starts at the host): 0.84 m off the lane centre", issue: 19}
    plan_tracking_error_max_m: {cause: "the controller lags the plan in the arcs", issue: 19}
    planner_failures: {cause: "speed plans infeasible in the arcs (8 failures, brake spikes)", issue: 19}
