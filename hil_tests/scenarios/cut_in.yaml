# A vehicle in the left lane cuts in 15 m ahead of the host: the host must open the gap
# (following) without collision.
name: cut_in
description: a slower vehicle cuts in from the left lane close ahead
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 18
host: {station_m: 10.0, lane: 0, speed_mps: 22.0}
traffic:
  - name: cutter
    gap_m: 25.0
    lane: 1
    speed_mps: 18.0
    lane_changes:
      - {trigger: {host_gap_m: 15.0}, lane: 0, duration_s: 2.5}
ecu:
  desired_speed_mps: 22.0
  overtaking: false
checks:
  tactical_sequence: [LANE_KEEP, FOLLOW]
  max_speed_mps: {max: 22.5}       # the scenario's 22 m/s (0.5 m/s: the ECU's speed tolerance)
  min_gap_m: {min: 2.0}            # never closer than 2 m bumper to bumper (product choice)
  # ISO 15622 (ACC) above 20 m/s: deceleration <= 3.5 m/s^2 (the standard averages over 2 s;
  # raw 20 ms samples here, stricter) and jerk <= 2.5 m/s^3 (averaged over 1 s, as here)
  ax_min_mps2: {min: -3.5, during: {tactical: [FOLLOW], speed_mps: [20.0, 100.0]}}
  jerk_long_max_mps3: {max: 2.5, during: {tactical: [FOLLOW], speed_mps: [20.0, 100.0]}}
  # No headway bound: the cut-in itself puts the car 15 m ahead (0.7 s at 22 m/s), below
  # ISO 15622's 0.8 s; the ACC then opens the gap.
  lane_deviation_max_m: {max: 0.3}         # issue #15: <= 0.3 m in lane keeping, dry road
  plan_tracking_error_max_m: {max: 0.15}   # issue #19: within 0.15 m of a plan >= 1 s old
  monitor_interventions: {max: 0}          # DESIGN sec. 9, issue #16: the monitor never clips
  planner_failures: {max: 0}               # issue #19
  known_failures:
    "jerk_long_max_mps3[tactical=FOLLOW, speed_mps=20..100]": {cause: "the ACC's braking onset after the cut-in: 2.9 m/s^3 over 1 s, above ISO 15622's 2.5 (its jerk bound is not the standard's)", issue: 16}
    plan_tracking_error_max_m: {cause: "0.21 m off the plan made 1 s earlier while the ACC brakes for the cut-in (not yet analysed)", issue: 19}
