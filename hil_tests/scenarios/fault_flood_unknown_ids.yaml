# Fault injection (docs/faults.md): a second node floods the bus with unknown IDs (0x600 up) at its free capacity from 4 s to 8 s
name: fault_flood_unknown_ids
description: a second node floods the bus with unknown IDs (0x600 up) at its free capacity from 4 s to 8 s
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 10
host: {station_m: 10.0, lane: 0, speed_mps: 20.0}
ecu:
  desired_speed_mps: 20.0
faults:
  mode: realtime                 # a flood is a rate on the wall clock
  injector:
    floods: [{kind: unknown_ids, from_s: 4.0, until_s: 8.0, load_fraction: 1.0}]
checks:
  allowed_controller_states: ['OFF', ACTIVE]
  final_controller_states: [ACTIVE]
  diag_counters: {RxUnknownIds: {min: 5000}}
  deadline_misses_ecu: {max: 3}  # the ECU's own (a stall of the machine adds raw misses);
                                 # never 5 in a row (SAFE_STOP)
  steer_within_monitor: true
