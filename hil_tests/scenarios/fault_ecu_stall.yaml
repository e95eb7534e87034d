# Fault injection (docs/faults.md): the ECU process is stopped (SIGSTOP) at 4 s for 300 ms, then continued
name: fault_ecu_stall
description: the ECU process is stopped (SIGSTOP) at 4 s for 300 ms, then continued
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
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
    # the plant's command timeout, from the ECU's last commands: 100 ms, + up to 10 ms until
    # the plant reads them, + up to 20 ms until its next SIM_Status, + one ECU cycle (20 ms)
    # for the realtime bench (measured 129-138 ms)
    - {onset_s: 3.9, onset: ecu_silent, plant_command_timeout: true, within_s: 0.15}
  max_status_frames_per_cycle: 3   # no catch-up burst after SIGCONT (15 slots were missed;
                                   # an overrun cycle and the next may share one window)
  deadline_misses_ecu: {min: 1, max: 4}   # the machine ran on (the platform witness was not
                                          # stalled): the misses are the ECU's, not explained away
                                          # (the raw count may add the machine's own stalls)
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
