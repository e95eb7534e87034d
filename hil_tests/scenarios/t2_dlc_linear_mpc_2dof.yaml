# Paper Test 2 (sec. 5.2, Figure 8): ISO 3888-1 double lane change at a constant 20 m/s,
# controller: linear 2-DOF MPC, no path planning.
name: t2_dlc_linear_mpc_2dof
description: double lane change at 20 m/s, linear 2-DOF MPC, no path planning (paper Test 2)
map: ../../ecu/calib/data/maps/t2_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 14
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
  lateral_accel_max_mps2: 8.0     # no speed reduction for the course (paper: constant 20 m/s)
  lateral_jerk_max_mps3: 100.0    # a severe lane change: not the ISO 11270 lane-keeping 5 m/s^3
  controller: linear_mpc_2dof
  planning: false
  overtaking: false
checks:
  # Known result, asserted as such: with the same weights as the LTV-MPC, the linear bicycle
  # MPC (linear tyres) tracks the raw profile into tyre saturation and loses stability after
  # the last gate: a growing oscillation leaves the road at s ~ 240 m, 30 m after the course
  # (paper: "the largest tracking errors and lateral accelerations").
  road_departure: true
  cone_gates_hit: {min: 1}         # it fails the ISO 3888-1 course
  tactical_sequence: [LANE_KEEP]
  max_speed_mps: {max: 20.5}       # paper: a constant 20 m/s
