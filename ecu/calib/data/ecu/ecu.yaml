# ECU process calibration (schema: ecu/calib/ecu_config.py). SI units.
control_config: control.yaml      # LTV-MPC, ACC MPC, monitor, actuation (ecu/calib/control_config.py)
planning_config: planning.yaml    # path/speed planning, lane change (ecu/calib/planning_config.py)

loop:
  cycle_time_s: 0.02              # paper Ts
  compute_budget_s: 0.018         # beyond this the cycle sends the last safe command
  actuation_latency_s: 0.03       # realtime: measurement age (~10 ms) + send phase + the plant's
                                  # next step: the MPC predicts the state this far ahead
  tx_phase_s: 0.010               # realtime: frames sent 10 ms after the cycle start (if done):
                                  # a steady command period (realtime compute p99 ~9 ms)
  planning_period_s: 0.1          # planner rate (and at once on a tactical event)
  gc_in_slack: true               # gc.freeze() at start, young-generation collection in slack time
  sched_fifo_priority: null       # e.g. 50 for SCHED_FIFO where permitted
  cpus: []                        # CPU affinity, e.g. [1]
  lock_memory: false              # mlockall where permitted
  lockstep_sync_timeout_s: 5.0    # lockstep: no SIM_Sync for this long (wall) = plant gone
  stall_trace_s: null             # diagnostics: dump all Python stacks to stderr when a cycle
                                  # is still running this long after its start (e.g. 0.03)

supervision:
  timeout_factor: 5.0             # stale after 5 cycle times without a good frame
  errors_to_invalid: 5            # invalid after 5 rejections (CRC, counter, length, range)...
  error_window_s: 1.0             # ...within 1 s
  good_frames_to_recover: 10      # a run of good frames before an invalid message is valid again
  engage_after_valid_s: 0.1       # all inputs valid this long before engaging
  resume_after_s: 2.0             # SAFE_STOP -> ACTIVE when the cause is gone this long (moving)
  qp_fallback_cycles_to_soft_disable: 25   # 0.5 s on the fallback chain -> SAFE_STOP
  deadline_misses_to_soft_disable: 5       # consecutive
  planner_failures_to_soft_disable: 25     # consecutive cycles on a fallback plan (0.5 s): the
                                           # fallback path (lane centre blended in from the host)
                                           # is drivable for that long
  messages:                       # reaction when a consumed message is invalid
    ESP_WheelSpeeds: soft_disable
    IMU_Data: soft_disable
    EPS_Status: immediate_disable
    PCM_Powertrain: soft_disable
    ESP_Brake: soft_disable
    LOC_Pose: soft_disable
    LOC_Motion: soft_disable
    RADAR_Header: degrade
    RADAR_Object: degrade

plausibility:                     # E2E-valid, in-range frames that cannot be true (ecu/safety/plausibility.py):
                                  # rejected like a corrupted frame, fault LOC_IMPLAUSIBLE
  station_margin_m: 100.0         # a LOC_Pose is on the map up to 100 m beyond either end...
  lateral_margin_m: 10.0          # ...and 10 m beyond the outer road edges
  projection_tolerance_m: 0.5     # its projection onto the centreline must be a foot point
  accel_max_mps2: 15.0            # reachable from the previous pose: (v + a dt) dt + tolerance
  position_tolerance_m: 5.0
  batch_s: 0.04                   # frames drained in one cycle share its time stamp

tactical:                         # paper sec. 4.1-4.2 (ecu/tactical/state_machine.py)
  free_headway_s: 5.0             # lane keeping beyond this headway
  lane_change_headway_s: 2.5      # a lane change needs at least this headway
  follow_headway_s: 2.0           # ACC desired time headway tau_d (Table A1)
  prepare_headway_s: 2.6          # following a slower car with the adjacent lane free
  headway_hysteresis_s: 0.5
  pass_distance_m: 20.0           # D: pass the overtaken car by this before returning
  overtake_speed_margin_mps: 1.0  # overtake only leads slower than desired speed - margin
  adjacent_gap_front_m: 20.0      # free space needed in the target lane, ahead...
  adjacent_gap_rear_m: 15.0       # ...and behind, over a lane change
  lane_change_duration_s: 5.0
  in_lane_tolerance_m: 0.35
  min_dwell_s: 1.0
  radar_range_m: 150.0
  headway_speed_floor_mps: 5.0    # headway = gap / max(v, 5 m/s): slow behind a stopped car is following
  overtaking_enabled: true

objects:                         # the footprint assumed for a radar-tracked object (the radar
                                  # reports the range to its rear, no size): its centre is half
  length_m: 4.8                   # the length beyond; tactical gaps and the planner's obstacle
  width_m: 1.9                    # box use it (ecu/calib/ecu_config.py ObjectParams)

safe_stop:
  decel_mps2: 2.0
  jerk_mps3: 2.5

degraded:
  speed_factor: 0.8

standstill:                       # stop-and-go behind a stopped lead, end of a safe stop
  engage_speed_mps: 2.0
  lead_stopped_speed_mps: 0.5
  hold_brake_torque_nm: 2500.0    # all four wheels: holds 1800 kg on a 14 % grade

driving:
  desired_speed_mps: 25.0
  lateral_accel_max_mps2: 4.9    # scenario limit (paper: 0.5 g)
  planner_lateral_margin: 0.95    # the speed planner plans to 95 % of it
  planner_lateral_jerk_margin: 0.8  # ... and the path's lateral jerk to 80 % of the monitor's
                                    # ISO 11270 limit: 20 % is left to the MPC's corrections
                                    # (at 0.98 the MPC tracked the ISO 3888-1 path at its jerk
                                    # limit, 0.45 m behind the plan, and touched a cone)
  monitor_lateral_margin: 1.3     # monitor envelope >= 1.3 x the planner limit

secoc:                            # docs/secoc.md
  window_steps: 5                 # = the plant's command timeout (5 x 20 ms, DESIGN.md §7):
                                  # an older command is not used by the actuators anyway

spoofed_frames_to_fault: 3
