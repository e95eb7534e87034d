# Fault injection (docs/faults.md): the EPS steering-angle sensor falls silent from 5 s (EPS_Status)
name: fault_silence_steering_sensor
description: the EPS steering-angle sensor falls silent from 5 s (EPS_Status)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: silence, messages: [EPS_Status], from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, FAULT]
  required_controller_states: [FAULT]
  reactions:
    - {onset_s: 5.0, controller_states: [FAULT], fault_code: INPUT_TIMEOUT, within_s: 0.08}
    - {onset_s: 5.0, plant_command_timeout: true, within_s: 0.1}
  diag_counters: {RxTimeouts: {min: 1}}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
