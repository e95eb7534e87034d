# The host starts to overtake a slow car; a vehicle in the target lane ahead brakes hard and
# fills the lane: the lane change is aborted and the host returns behind the slow car.
name: overtake_aborted
description: overtaking aborted because the adjacent lane fills up
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 18
host: {station_m: 10.0, lane: 0, speed_mps: 16.0}
traffic:
  - name: slow_car
    gap_m: 40.0
    lane: 0
    speed_mps: 12.0
  - name: left_lane_car
    gap_m: 75.0
    lane: 1
    speed_mps: 16.0
    speed_profile:
      - {trigger: {time_s: 1.0}, target_speed_mps: 3.0, accel_mps2: 4.0}
ecu:
  desired_speed_mps: 20.0
checks:
  tactical_prefix: [FOLLOW, LANE_CHANGE, RETURN_BACK]
  min_gap_m: {min: 2.0}            # never closer than 2 m bumper to bumper (product choice)
  min_clearance_m: {min: 1.6}      # adjacent 3.75 m lanes, 1.85 m cars, 0.3 m lane tolerance
  lane_deviation_max_m: {max: 0.3}         # issue #15: <= 0.3 m in lane keeping
  plan_tracking_error_max_m: {max: 0.15}   # issue #19: within 0.15 m of a plan >= 1 s old
  monitor_interventions: {max: 0}          # DESIGN sec. 9, issue #16: the monitor never clips
  planner_failures: {max: 0}               # issue #19: no planner failure on a bundled road
  known_failures:
    lane_deviation_max_m: {cause: "0.33 m off the lane centre after the return (hand-over before the lane centre)", issue: 19}
    plan_tracking_error_max_m: {cause: "the abort's return: 0.72 m off the plan made 1 s earlier (the plan changed, the controller lags)", issue: 19}
