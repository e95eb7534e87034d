# Paper Test 2 (sec. 5.2, Figure 8): ISO 3888-1 double lane change at a constant 20 m/s,
# controller: LTV-MPC (5-DOF), no path planning.
name: t2_dlc_ltv_mpc
description: double lane change at 20 m/s, LTV-MPC (5-DOF), no path planning (paper Test 2)
map: ../../ecu/calib/data/maps/t2_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 14
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
  lateral_accel_max_mps2: 8.0     # no speed reduction for the course (paper: constant 20 m/s)
  lateral_jerk_max_mps3: 100.0    # a severe lane change: not the ISO 11270 lane-keeping 5 m/s^3
  controller: ltv_mpc
  planning: false
  overtaking: false
checks:
  tactical_sequence: [LANE_KEEP]
  max_speed_mps: {max: 20.5}       # paper: a constant 20 m/s through the course
  min_speed_mps: {min: 19.0}       # (5 % below it: the speed is held, not traded for the course)
  cone_gates_hit: {max: 0}         # ISO 3888-1: a run counts only if no cone is hit
  monitor_interventions: {max: 0}  # DESIGN sec. 9, issue #16: the monitor never clips
  known_failures:
    cone_gates_hit: {cause: "tracking the raw profile's corners without planning: one gate hit by 0.10 m (paper: the largest errors after the linear MPC)", issue: 19}
