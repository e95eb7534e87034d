# Fault injection (docs/faults.md): consecutive IMU_Data frames swapped from 5 s (alive counters out of order)
name: fault_reorder_imu
description: consecutive IMU_Data frames swapped from 5 s (alive counters out of order)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: reorder, messages: [IMU_Data], from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_E2E, within_s: 0.12}
  diag_counters: {RxCounterErrors: {min: 5}}
  e2e_errors: {max: 2000}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
