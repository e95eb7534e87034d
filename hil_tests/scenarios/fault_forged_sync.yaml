# Fault injection (issue #23, docs/faults.md, docs/secoc.md): at 5 s a second node sends one
# lockstep SIM_Sync with the real step + 50, E2E-correct (continuing the plant's alive
# counter) but without the SecOC key. The ECU must reject it by its MAC (ADAS_Diag
# RxAuthErrors), its clock must not jump (no lockstep timeout of the plant: the ECU answers
# every real step) and control goes on (ACTIVE); the logger's clock ignores it too.
name: fault_forged_sync
description: a forged SIM_Sync (step + 50) at 5 s, rejected by its MAC
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 8
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  injector:
    forge_sync:
      - {at_s: 5.0, step_offset: 50}
checks:
  allowed_controller_states: ['OFF', ACTIVE]
  final_controller_states: [ACTIVE]
  diag_counters: {RxAuthErrors: {min: 1, max: 1}}
  lockstep_timeouts: {max: 0}    # the issue's forged sync was followed by 49
  e2e_errors: {max: 1}           # the log sees the forged frame's step jump (no key)
  steer_within_monitor: true
