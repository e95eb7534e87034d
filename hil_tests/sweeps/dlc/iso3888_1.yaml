# Issue #16: the ISO 3888-1 double lane change (ecu/calib/data/maps/iso3888_1_dlc.yaml: the course at
# s = 250..360 m after a 250 m approach) with the shipped default calibration and the full stack
# (LTV-MPC, path and speed planning, the default ISO 11270 limits: lateral jerk 5 m/s^3). Not a
# bundled scenario: the base of hil_tests/sweeps/dlc_speeds.yaml, which sets the entry speed.
name: iso3888_1_dlc
description: ISO 3888-1 double lane change at a set entry speed, default calibration, full stack
map: ../../../ecu/calib/data/maps/iso3888_1_dlc.yaml
vehicle: ../../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 36                     # 250 m at the slowest course speed (~8 m/s) and the exit
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0          # the entry speed: the set speed (the sweep sets both)
checks:
  tactical_sequence: [LANE_KEEP]
  cone_gates_hit: {max: 0}         # ISO 3888: a run counts only if no cone is hit
  monitor_interventions: {max: 0}  # DESIGN sec. 9, issue #16: the monitor never clips
  max_abs_ay_mps2: {max: 4.9}      # the ECU's lateral-acceleration limit (ecu.yaml driving, 0.5 g)
  jerk_lat_max_mps3: {max: 5.0}    # ISO 11270 / UN R79: 5 m/s^3, the ECU's own monitor limit
  # in the course (s = 250..360 m): driven through, not stopped in, and not faster than the
  # entry speed (+0.5 m/s, the ECU's speed tolerance): min/max are the course speed
  min_speed_mps: {min: 0.5, during: {station_m: [250, 360]}}
  max_speed_mps: {max: 20.5, during: {station_m: [250, 360]}}
