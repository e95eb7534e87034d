# Fault injection (docs/faults.md): both lanes closed by stopped vehicles side by side: no
# lateral corridor exists past them, so a path around them is infeasible; the ECU must follow
# and stop behind them, never steer into the gap.
name: fault_infeasible_qp
description: both lanes closed by two stopped cars 80 m ahead (no feasible path around them)
map: ../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 16
host: {station_m: 10.0, lane: 0, speed_mps: 15.0}
traffic:
  - {name: blocker_right, gap_m: 80.0, lane: 0, speed_mps: 0.0}
  - {name: blocker_left, gap_m: 80.0, lane: 1, speed_mps: 0.0}
ecu:
  desired_speed_mps: 15.0
faults:
  mode: lockstep
checks:
  # the path QP has no solution past the blockers: the planner returns its fallback (counted
  # in PlannerFailures); 25 cycles in a row on it (0.5 s) make a SAFE_STOP (PLANNER_FAILED)
  # that ends at standstill behind them. Onset: the blockers within the look-ahead with no
  # free lane while the tactical layer leaves FOLLOW (4.5 s in this scenario).
  allowed_controller_states: ['OFF', ACTIVE, SAFE_STOP]
  required_controller_states: [SAFE_STOP]
  reactions:
    - {onset_s: 4.5, controller_states: [SAFE_STOP], fault_code: PLANNER_FAILED, within_s: 1.0}
  diag_counters: {PlannerFailures: {min: 1}}
  tactical_prefix: [FOLLOW]
  min_gap_m: {min: 2.0}
  final_speed_mps: {max: 0.2}
  ax_min_mps2: {min: -5.0}
  steer_within_monitor: true
