# Fault injection (docs/faults.md): SteerWheelAngle sent as 600 deg (DBC range +-500) with a valid CRC from 5 s
name: fault_out_of_range_steering
description: SteerWheelAngle sent as 600 deg (DBC range +-500) with a valid CRC from 5 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: raw_value, messages: [EPS_Status], signal: SteerWheelAngle, physical: 600.0, from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, FAULT]
  required_controller_states: [FAULT]
  reactions:
    - {onset_s: 5.0, controller_states: [FAULT], fault_code: INPUT_RANGE, within_s: 0.08}
    - {onset_s: 5.0, plant_command_timeout: true, within_s: 0.1}
  diag_counters: {RxRangeErrors: {min: 5}}
  e2e_errors: {max: 1000}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
