# Paper Test 5 (sec. 5.5): overtaking on a 550 m curved road. Obstacle at 15 m/s, 30 m ahead,
# host at 20 m/s, v <= 20 m/s, ay <= 0.4 g. Paper: ~13 m/s while waiting; yaw rate ~6 deg/s,
# ay 0.20 g, ax in [-2.9, 1.2] m/s^2, compute < 25 ms per cycle.
name: t5_overtake_curved
description: overtaking on a 550 m curved road (paper Test 5)
map: ../../config/maps/t5_curved.yaml
vehicle: ../../config/vehicles/e_class_sedan.yaml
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
  max_speed_mps: {max: 20.5}
  max_abs_ay_mps2: {max: 3.92}
  max_abs_yaw_rate_dps: {max: 10.0}
  ax_min_mps2: {min: -2.95}     # paper -2.9 (the ACC's braking authority); measured -2.90
  ax_max_mps2: {max: 2.0}
  min_gap_m: {min: 5.0}
  max_abs_lateral_error_m: {max: 0.3}
