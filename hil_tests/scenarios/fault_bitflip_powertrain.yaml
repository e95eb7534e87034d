# Fault injection (docs/faults.md): a payload bit of every PCM_Powertrain frame inverted from 5 s (E2E CRC fails)
name: fault_bitflip_powertrain
description: a payload bit of every PCM_Powertrain frame inverted from 5 s (E2E CRC fails)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: bit_flip, messages: [PCM_Powertrain], from_s: 5.0, bits: [20]}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_E2E, within_s: 0.14}
  diag_counters: {RxCrcErrors: {min: 5}}
  e2e_errors: {max: 1000}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
