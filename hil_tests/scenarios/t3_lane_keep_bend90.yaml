# Paper Test 3 (sec. 5.3): lane keeping on a challenging course, a 90 deg bend of R = 50 m,
# about 250 m in all, "as quickly as it can" with v <= 25 m/s and ay <= 0.5 g.
# Paper: ~13 m/s in the bend, ay max 0.49 g, yaw rate max ~18 deg/s, ax in [-2, 1.5] m/s^2.
name: t3_lane_keep_bend90
description: lane keeping through a 90 deg bend, R = 50 m (paper Test 3)
map: ../../config/maps/t3_bend90.yaml
vehicle: ../../config/vehicles/e_class_sedan.yaml
duration_s: 13.5
host: {station_m: 5.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 4.9
checks:
  tactical_sequence: [LANE_KEEP]
  max_speed_mps: {max: 25.5}
  max_abs_ay_mps2: {max: 5.2}
  max_abs_yaw_rate_dps: {max: 20.0}
  ax_min_mps2: {min: -3.5}
  ax_max_mps2: {max: 2.0}       # paper 1.5; ours 1.76: the plan's 1.5 plus the 4->5 upshift at the start
  max_abs_lateral_error_m: {max: 0.4}
