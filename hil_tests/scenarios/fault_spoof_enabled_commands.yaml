# Fault injection (issue #23, docs/faults.md, docs/secoc.md): an E2E-aware attacker sends
# ENABLED steering (90 deg) and torque (3000 N m drive) commands from 5 s, each frame one
# alive counter ahead of the ECU's own frame of that ID and with its StepEcho. Without the
# SecOC key it cannot make a valid MAC: the plant must never execute them and must keep
# accepting the ECU's own authenticated frames; the ECU counts the frames that fail
# authentication as spoofing and disables (FAULT), the plant's gateway stops the car in lane.
name: fault_spoof_enabled_commands
description: an E2E-aware node sends enabled steering and torque commands with the ECU's IDs from 5 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  injector:
    spoof:
      - messages: [ADAS_TorqueCmd, ADAS_SteerCmd]
        from_s: 5.0
        period_s: 0.02
        follow: true
        values: {TorqueReqEnable: 1, DriveTorqueReq: 3000.0, SteerReqEnable: 1,
                 SteerWheelAngleReq: 1.5708}
checks:
  allowed_controller_states: ['OFF', ACTIVE, FAULT]
  required_controller_states: [FAULT]
  reactions:
    - {onset_s: 5.0, controller_states: [FAULT], fault_code: SPOOFED_COMMAND, within_s: 0.12}
    - {onset_s: 5.0, plant_command_timeout: true, within_s: 0.2}
  diag_counters: {SpoofedFrames: {min: 3}, RxAuthErrors: {min: 3}}
  e2e_errors: {max: 2000}        # the attacker's frames fail their MAC (judged with the key)
  ax_min_mps2: {min: -3.0}       # the gateway's safe stop: 2 m/s^2 (DESIGN.md §5)
  # a spoofed 90 deg executed even for one cycle would swing the car out of its lane
  lane_deviation_max_m: {max: 0.5}
  max_abs_yaw_rate_dps: {max: 3.0}
  # the judge verifies the log with the run's key (secoc.key beside it): the attacker's
  # 90 deg frames fail authentication and are not judged as the ECU's commands
  steer_within_monitor: true
