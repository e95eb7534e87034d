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

tracking:                         # object tracks in road coordinates (ecu/perception/tracker.py)
  sensors:                        # where each sensor sees (the blind-zone test)
    - sensor_id: 0                # front radar: the plant's radar (plant_sim/scenario.py RadarOptions)
      min_range_m: 0.5            # its minimum range: closer objects are not reported
      range_m: 200.0
      half_fov_deg: 30.0
  gate_station_m: 4.0             # association gate along the road (~ one car length)...
  gate_station_per_speed_s: 0.5   # ...widened by 0.5 s x the speed difference
  gate_offset_m: 1.5              # lateral gate: under half a lane (3.5 m), so lanes do not swap
  confirm_hits: 2                 # two radar scans (100 ms) before a track is reported
  coast_max_s: 0.5                # dropouts: 10 radar scans (50 ms) without the object
  tentative_coast_max_s: 0.1      # an unconfirmed track is dropped after 2 missed scans
  blind_zone_gap_m: 3.0           # ahead of the bumper: min range 0.5 m, and the 30 deg FOV
                                  # misses a car overlapping by half its width up to ~2 m
  blind_zone_rear_m: 0.5          # contact: the track's rear is kept at the front bumper
  blind_zone_lateral_margin_m: 0.3
  alpha_station: 0.5              # alpha-beta filter gains per scan (smoothing of ~2 scans)
  alpha_speed: 0.5
  beta_accel: 0.1                 # deceleration from the speed residuals (~0.5 s to settle)
  alpha_offset: 0.5
  beta_lateral: 0.1
  accel_abs_max_mps2: 12.0        # beyond any tyre (mu <= 1.2)
  lateral_speed_abs_max_mps: 3.0  # beyond a lane change (~1 m/s) and a cut-in (~1.5 m/s)

collision_mitigation:             # FCW + AEB (ecu/safety/collision_mitigation.py)
  enabled: true
  path_margin_m: 0.3              # in path: boxes overlap widened by 0.3 m per side (the
                                  # overtake passes at >= 1.0 m clearance, the issue's sweep)
  path_lateral_accel_mps2: 3.0    # the plan counts as far as the host gets sideways at ISO 11270's
                                  # 3 m/s^2 (lane-keeping envelope) by the time it arrives
  lateral_prediction_max_s: 2.0   # lateral motion extrapolated <= 2 s (a lane change ~5 s)
  horizon_s: 4.0                  # threats within TTC 4 s (Euro NCAP FCW/AEB act below ~2.6 s)
  min_closing_speed_mps: 0.5
  stop_margin_m: 1.0              # stop 1 m behind the object
  reaction_time_s: 0.2            # request to full pressure: the brakes' 150-200 ms build-up
  fcw_ttc_s: 2.0                  # FCW at TTC 2 s (ISO 15623 FVCWS warns in this range; UN R152
                                  # asks the warning >= 0.8 s before emergency braking)
  fcw_decel_mps2: 3.5             # or more than ACC's authority is needed (ISO 15622: 3.5)
  fcw_min_s: 1.0                  # a warning lasts >= 1 s (perceivable; product choice)
  partial_decel_trigger_mps2: 4.0 # brake when the ACC (ISO 15622, -3.5 m/s^2) cannot avoid
  partial_decel_mps2: 4.0         # partial (warning) braking ~4 m/s^2 (ISO 22839 CMBS stages)
  full_decel_trigger_mps2: 5.0    # full braking once a_req > 5 m/s^2: beyond partial braking
                                  # with margin (product choice)
  full_ttc_s: 1.0                 # or TTC <= 1 s: a collision is then imminent (product choice)
  full_decel_max_mps2: 10.0       # the brakes' reach (6000 N m / 1800 kg / 0.36 m = 9.3)
  friction_use: 0.95              # full braking asks 0.95 mu g: ~9.3 m/s^2 dry (mu 1.0)
  decel_gain: 1.2                 # partial braking asks 1.2 x a_req (at least 4 m/s^2)
  jerk_mps3: 100.0                # request onset (the actuator's build-up is slower: 150-200 ms)
  release_jerk_mps3: 10.0         # ramp-out after the threat (no step back to the ACC)
  release_closing_speed_mps: 0.5  # threat gone: no longer closing in...
  release_decel_mps2: 1.0         # ...and what remains needs <= 1 m/s^2 (a third of the
                                  # ACC's -2.9 m/s^2): not while a lead still brakes hard
  release_confirm_s: 0.1
  standstill_speed_mps: 0.3
  hold_decel_mps2: 3.0            # hold at standstill (1800 kg x 0.36 m x 3 = 1944 N m)
  hold_min_s: 2.0                 # hold >= 2 s after stopping (product choice; no roll-on)
  hold_release_gap_m: 3.0         # hold until the object ahead is beyond 3 m...
  hold_release_speed_mps: 1.0     # ...or drives away at >= 1 m/s
  brake_rate_nmps: 120000.0       # monitor rate while AEB brakes: 100 m/s^3 x 1800 kg x 0.36 m
                                  # = 64800 N m/s requested, with margin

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
