# Fault injection (docs/faults.md): the ECU process is stopped (SIGSTOP) at 4 s for 300 ms, then continued
name: fault_ecu_stall
description: the ECU process is stopped (SIGSTOP) at 4 s for 300 ms, then continued
map: ../../config/maps/t4_straight.yaml
vehicle: ../../config/vehicles/e_class_sedan.yaml
duration_s: 10
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: realtime                 # a stall is wall-clock time the ECU does not get
  process:
    - {kind: stall, at_s: 4.0, duration_s: 0.3}
checks:
  allowed_controller_states: ['OFF', ACTIVE, DEGRADED, SAFE_STOP]
  final_controller_states: [ACTIVE]
  reactions:
    - {onset_s: 3.9, onset: ecu_silent, plant_command_timeout: true, within_s: 0.14}
  max_status_frames_per_cycle: 3   # no catch-up burst after SIGCONT (15 slots were missed;
                                   # an overrun cycle and the next may share one window)
  deadline_misses: {min: 1, max: 4}
  deadline_misses_ecu: {min: 1, max: 4}   # the machine ran on (the platform witness was not
                                          # stalled): the misses are the ECU's, not explained away
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
