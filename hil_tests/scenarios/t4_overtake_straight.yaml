# Paper Test 4 (sec. 5.4): overtaking a vehicle on a 450 m straight road.
# Obstacle in the right lane at 15 m/s, 30 m ahead; host starts at 20 m/s; v <= 25 m/s,
# ay <= 0.5 g. Paper: follows, then LC, LKP, RB; yaw rate ~4 deg/s, ay 0.18 g,
# ax in [-2.9, 1.0] m/s^2, compute < 10 ms per cycle.
name: t4_overtake_straight
description: overtaking on a 450 m straight (paper Test 4)
map: ../../config/maps/t4_straight.yaml
vehicle: ../../config/vehicles/e_class_sedan.yaml
duration_s: 24
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
traffic:
  - name: obstacle
    gap_m: 30.0
    lane: 0
    speed_mps: 15.0
ecu:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 4.9
checks:
  tactical_sequence: [FOLLOW, LANE_CHANGE, LANE_KEEP_PASS, RETURN_BACK, LANE_KEEP]
  max_speed_mps: {max: 25.5}
  max_abs_ay_mps2: {max: 4.9}
  max_abs_yaw_rate_dps: {max: 8.0}
  ax_min_mps2: {min: -2.95}     # paper -2.9 (the ACC's braking authority); measured -2.90
  ax_max_mps2: {max: 2.0}
  min_gap_m: {min: 5.0}
  max_abs_lateral_error_m: {max: 0.3}
