# Fault injection (docs/faults.md): ESP_Brake frames cut to 6 bytes (wrong DLC) from 5 s to 7 s
name: fault_wrong_dlc_brake
description: ESP_Brake frames cut to 6 bytes (wrong DLC) from 5 s to 7 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: wrong_dlc, messages: [ESP_Brake], from_s: 5.0, until_s: 7.0, dlc: 6}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  final_controller_states: [ACTIVE]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_E2E, within_s: 0.14}
  diag_counters: {RxLengthErrors: {min: 5}}
  e2e_errors: {max: 1000}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
