# Fault injection (docs/faults.md): LOC_Pose and LOC_Motion delayed by 150 ms from 5 s to 7 s (longer than their 100 ms timeout at the onset)
name: fault_delay_localisation
description: LOC_Pose and LOC_Motion delayed by 150 ms from 5 s to 7 s (longer than their 100 ms timeout at the onset)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: delay, messages: [LOC_Pose, LOC_Motion], from_s: 5.0, until_s: 7.0, delay_s: 0.15}
checks:
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  final_controller_states: [ACTIVE]   # SAFE_STOP resumes 2 s after the cause is gone
  reactions:
    - {onset_s: 5.0, controller_states: [SAFE_STOP], fault_code: LOC_LOST, within_s: 0.14}
  diag_counters: {RxTimeouts: {min: 1}}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
