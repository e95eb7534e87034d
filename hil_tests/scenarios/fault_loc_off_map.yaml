# Fault injection (docs/faults.md, issue #23): LOC_Pose.PosX sent as 8000 m (far beyond the 600 m map, inside the DBC range) with a valid CRC and counter from 5 s
name: fault_loc_off_map
description: LOC_Pose.PosX sent as 8000 m (off the map, in the DBC range) with a valid CRC and counter from 5 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: raw_value, messages: [LOC_Pose], signal: PosX, physical: 8000.0, from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: LOC_IMPLAUSIBLE, within_s: 0.12}
  diag_counters: {RxImplausible: {min: 5}, CycleExceptions: {max: 0}}
  e2e_errors: {max: 0}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
