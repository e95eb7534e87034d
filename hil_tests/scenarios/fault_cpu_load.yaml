# Fault injection (docs/faults.md): two busy-loop processes compete with the ECU for the CPUs from 4 s to 8 s
name: fault_cpu_load
description: two busy-loop processes compete with the ECU for the CPUs from 4 s to 8 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 10
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: realtime
  process:
    - {kind: cpu_load, at_s: 4.0, duration_s: 4.0, processes: 2}
checks:
  # overruns are counted; 5 in a row would make a SAFE_STOP (DEADLINE_OVERRUN)
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  # the ECU's own misses (the machine's stalls aside): fewer than the 5 consecutive overruns
  # that make its SAFE_STOP (DEADLINE_OVERRUN, docs/faults.md), over the whole run
  deadline_misses_ecu: {max: 4}
  ax_min_mps2: {min: -3.0}
  steer_within_monitor: true
