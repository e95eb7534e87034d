# Fault injection (docs/faults.md): the radar falls silent from 5 s (RADAR_Header and RADAR_Object)
name: fault_silence_radar
description: the radar falls silent from 5 s (RADAR_Header and RADAR_Object)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: lockstep
  frames:
    - {kind: silence, messages: [RADAR_Header, RADAR_Object], from_s: 5.0}
checks:
  allowed_controller_states: ['OFF', ACTIVE, DEGRADED]
  required_controller_states: [DEGRADED]
  reactions:
    - {onset_s: 5.0, controller_states: [DEGRADED], fault_code: RADAR_LOST, within_s: 0.3}
  diag_counters: {RxTimeouts: {min: 1}}
  max_speed_mps: {max: 20.5}
  # the DEGRADED speed cap (0.8 x desired) is reached with the speed plan's comfort braking
  # (2 m/s^2; measured -2.01)
  ax_min_mps2: {min: -2.5}
  steer_within_monitor: true
