# Fault injection (docs/faults.md): the ECU process is killed (kill -9) at 4 s, 10 m into the
# R = 50 m bend of the T3 course (steering wheel at about 60 deg), and a new one is started
# 0.5 s later: it must engage from the measured steering angle, not from zero.
name: fault_ecu_kill_restart
description: the ECU is killed (kill -9) in a bend at 4 s and a new one started 0.5 s later
map: ../../ecu/calib/data/maps/t3_bend90.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 70.0, lane: 0, speed_mps: 10.0}
ecu:
  desired_speed_mps: 10.0
faults:
  mode: realtime                 # a process fault acts on wall-clock time
  process:
    - {kind: kill_restart, at_s: 4.0, duration_s: 0.5}
checks:
  allowed_controller_states: ['OFF', ACTIVE, DEGRADED, SAFE_STOP]
  final_controller_states: [ACTIVE]
  reactions:
    # the plant's command timeout, from the ECU's last commands: 100 ms, + up to 10 ms until
    # the plant reads them, + up to 20 ms until its next SIM_Status, + one ECU cycle (20 ms)
    # for the realtime bench (measured 129-138 ms)
    - {onset_s: 3.9, onset: ecu_silent, plant_command_timeout: true, within_s: 0.15}
    # the restart budget: a new process in control again within 5 s of the kill (interpreter
    # and imports, calibration, solver set-up, inputs valid again, engagement)
    - {onset_s: 3.9, onset: ecu_silent, controller_states: [ACTIVE], within_s: 5.0}
  ax_min_mps2: {min: -3.0}
  e2e_errors: {max: 10}          # the new ECU's alive counters start again at 0
  deadline_misses_ecu: {max: 4}  # the ECU's own: the new process's first cycles (imports
                                 # warming up), not the machine's stalls
  steer_within_monitor: true     # the restarted ECU engages from the measured angle
