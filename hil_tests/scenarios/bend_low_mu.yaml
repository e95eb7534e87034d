# A 90 deg bend (R = 80 m) on low friction (mu = 0.5): the speed plan must respect the
# friction circle with mu from the map (v_max = sqrt(mu g / |K|), DESIGN.md on eq. 22).
name: bend_low_mu
description: lane keeping through a bend on mu = 0.5
map: ../../ecu/calib/data/maps/bend_low_mu.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 26
host: {station_m: 5.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 4.9
checks:
  tactical_sequence: [LANE_KEEP]
  max_abs_ay_mps2: {max: 4.41}     # 0.9 mu g on mu = 0.5: the friction circle with a 10 % margin
  jerk_lat_max_mps3: {max: 5.0}    # ISO 11270 / UN R79: 5 m/s^3, the ECU's own monitor limit
  lane_deviation_max_m: {max: 0.3}         # issue #15: <= 0.3 m in lane keeping
  plan_tracking_error_max_m: {max: 0.15}   # issue #19: within 0.15 m of a plan >= 1 s old
  monitor_interventions: {max: 0}          # DESIGN sec. 9, issue #16: the monitor never clips
  planner_failures: {max: 0}               # issue #19: no planner failure on a bundled road
  known_failures:
    lane_deviation_max_m: {cause: "the plans drift to the outside of the lane in the wet arc: 0.80 m off the lane centre", issue: 19}
    plan_tracking_error_max_m: {cause: "the controller lags the plan in the wet arc", issue: 19}
    planner_failures: {cause: "speed plans infeasible in the arc (37 failures); the fallback brakes regardless of the lateral acceleration used", issue: 19}
