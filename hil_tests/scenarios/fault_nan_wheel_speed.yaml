# Fault injection (docs/faults.md): WheelSpeedFL sent as all ones (the NaN / not-available pattern, beyond its DBC range) with a valid CRC from 5 s
name: fault_nan_wheel_speed
description: WheelSpeedFL sent as all ones (the NaN / not-available pattern, beyond its DBC range) with a valid CRC from 5 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: raw_value, messages: [ESP_WheelSpeeds], signal: WheelSpeedFL, raw: all_ones, from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_RANGE, within_s: 0.08}
  diag_counters: {RxRangeErrors: {min: 5}}
  e2e_errors: {max: 1000}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
