# Adaptive following (paper sec. 2.3): the lead brakes at 3 m/s^2 to standstill; overtaking is
# off, so the host must follow and stop behind it (ISO 15622 style).
name: acc_lead_brakes_to_stop
description: ACC following a lead that brakes at 3 m/s^2 to standstill
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 25
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
traffic:
  - name: lead
    gap_m: 45.0
    lane: 0
    speed_mps: 20.0
    speed_profile:
      - {trigger: {time_s: 8.0}, target_speed_mps: 0.0, accel_mps2: 3.0}
ecu:
  desired_speed_mps: 22.0
  overtaking: false
checks:
  tactical_sequence: [FOLLOW]
  max_speed_mps: {max: 22.5}       # the scenario's 22 m/s (0.5 m/s: the ECU's speed tolerance)
  min_gap_m: {min: 2.0}            # stops behind the lead, >= 2 m bumper to bumper (product choice)
  final_speed_mps: {max: 0.2}      # at standstill at the end
  min_time_headway_s: {min: 0.8, during: {speed_mps: [5.0, 100.0]}}  # ISO 15622: 0.8 s at least
  # ISO 15622 (ACC): deceleration <= 3.5 m/s^2 above 20 m/s and <= 5 m/s^2 below 5 m/s (the
  # standard averages over 2 s; raw 20 ms samples here, stricter); jerk <= 2.5 m/s^3 above
  # 20 m/s and <= 5 m/s^3 below 5 m/s (averaged over 1 s, as here)
  ax_min_mps2:
    - {min: -3.5, during: {tactical: [FOLLOW], speed_mps: [20.0, 100.0]}}
    - {min: -5.0, during: {tactical: [FOLLOW], speed_mps: [0.0, 5.0]}}
  jerk_long_max_mps3:
    - {max: 2.5, during: {tactical: [FOLLOW], speed_mps: [20.0, 100.0]}}
    - {max: 5.0, during: {tactical: [FOLLOW], speed_mps: [0.0, 5.0]}}
  lane_deviation_max_m: {max: 0.3}         # issue #15: <= 0.3 m in lane keeping
  plan_tracking_error_max_m: {max: 0.15}   # issue #19: within 0.15 m of a plan >= 1 s old
  monitor_interventions: {max: 0}          # DESIGN sec. 9, issue #16: the monitor never clips
  planner_failures: {max: 0}               # issue #19: no planner failure on a bundled road
