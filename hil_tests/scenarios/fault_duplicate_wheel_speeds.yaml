# Fault: the brake system's wheel-speed frames are duplicated (repeated alive counter).
name: fault_duplicate_wheel_speeds
description: ESP_WheelSpeeds sent twice from 5 s (repeated E2E counter)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: duplicate, messages: [ESP_WheelSpeeds], from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: INPUT_E2E, within_s: 0.1}
  diag_counters: {RxCounterErrors: {min: 5}}
  steer_within_monitor: true
  e2e_errors: {max: 1000}        # the duplicates themselves, in the log
  ax_min_mps2: {min: -3.0}       # the safe stop decelerates at 2 m/s^2
