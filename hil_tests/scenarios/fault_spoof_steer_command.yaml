# Fault injection (docs/faults.md): a second node sends ADAS_SteerCmd (the ECU's own ID) from
# 5 s, E2E-correct with its own counters and the request disabled, as a stock ECU that is still
# transmitting does. The ECU must notice frames with its ID that it did not send and disable.
name: fault_spoof_steer_command
description: a second node sends the ECU's own steering-command ID from 5 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 10
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  injector:
    spoof:
      - {messages: [ADAS_SteerCmd], from_s: 5.0, period_s: 0.02}
checks:
  allowed_controller_states: ['OFF', ACTIVE, FAULT]
  required_controller_states: [FAULT]
  reactions:
    - {onset_s: 5.0, controller_states: [FAULT], fault_code: SPOOFED_COMMAND, within_s: 0.12}
    - {onset_s: 5.0, plant_command_timeout: true, within_s: 0.2}
  diag_counters: {SpoofedFrames: {min: 3}}
  e2e_errors: {max: 2000}        # two senders of one ID: the log sees its counters jump
  ax_min_mps2: {min: -3.0}

  steer_within_monitor: true
