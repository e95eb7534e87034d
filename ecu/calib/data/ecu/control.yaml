# Control-layer calibration (schema: ecu/calib/control_config.py, loaded by load_control_config).
# Vehicle parameters (mass, tyres, engine map, brake split) come from the shared vehicle file
# ecu/calib/data/vehicles/*.yaml, never from here. SI units unless a key says otherwise.

# Which trajectory controller runs: ltv_mpc (paper §3, 5-DOF model), or one of the §5.2
# comparison baselines: linear_mpc_2dof (linear bicycle MPC + separate P speed loop) or
# macadam_preview (MacAdam's optimal preview driver model + the same P speed loop).
controller: ltv_mpc
sample_time_s: 0.02          # Table A1 Ts
prediction_horizon: 50       # Table A1 Np
control_horizon: 50          # Table A1 Nu (inputs held after it)

# MPC input and per-step increment bounds, Table A1 (eqs. 51-52). Must lie inside the
# monitor's limits below (checked at load).
bounds:
  steer_wheel_angle_max_deg: 150.0
  wheel_torque_min_nm: -3000.0
  wheel_torque_max_nm: 1600.0
  steer_wheel_increment_max_deg: 15.0
  wheel_torque_increment_min_nm: -500.0
  wheel_torque_increment_max_nm: 300.0

# LTV-MPC weights (eq. 48) in the QP's scaled units: outputs in m and m/s, inputs in rad
# and kN m. Increment weights act on u_j - u_{j-1} (eq. 52's quantity); absolute-input
# weights default to 0 (a weight on |U| gives a steady-state offset in curves and on grades).
ltv_mpc:
  lateral_position_weight: 10.0   # per m^2
  speed_weight: 2.0               # per (m/s)^2
  steer_weight: 0.0               # per rad^2
  torque_weight: 0.0              # per (kN m)^2
  steer_increment_weight: 20.0    # per rad^2 per step
  torque_increment_weight: 20.0   # per (kN m)^2 per step
  model:
    speed_floor_mps: 1.0          # slip definitions (eqs. 41-42) use max(u, floor)
    slip_norm_epsilon: 1.0e-6     # sigma = sqrt(sx^2 + sy^2 + eps^2) (eq. 43, smooth at 0)
    combined_slip_cap: 0.9        # cap of sigma in sigma/(1 - sigma) (eq. 44)
    include_driving_resistance: true   # aero drag + rolling resistance in eq. 35 (deviation)

# Comparison controller of §5.2 (same QP builder, lateral only).
linear_mpc_2dof:
  lateral_position_weight: 10.0
  steer_weight: 0.0
  steer_increment_weight: 20.0
  speed_floor_mps: 1.0
  speed_gain_per_s: 1.0           # a = K (u_ref - u)
  accel_min_mps2: -3.5
  accel_max_mps2: 2.0

# Comparison driver model of §5.2: MacAdam's optimal preview control (refs. 6, 7), single-point
# preview on the linear 2-DOF model, transport delay + first-order lag (ecu/control/macadam.py).
macadam_preview:
  preview_time_s: 1.0             # T (<= prediction_horizon x sample_time_s: the reference)
  preview_points: 1               # single-point preview
  transport_delay_s: 0.1          # driver dead time (whole cycles)
  lag_time_constant_s: 0.1        # neuromuscular lag
  speed_floor_mps: 1.0
  speed_gain_per_s: 1.0           # the linear variant's P speed loop
  accel_min_mps2: -3.5
  accel_max_mps2: 2.0

# OSQP settings, fixed for reproducibility (DESIGN.md §8): no scaling (default scaling made
# sparse MPC QPs fail), fixed adaptive-rho interval (no wall-clock rule), no time limit.
osqp:
  eps_abs: 1.0e-4
  eps_rel: 1.0e-4
  # Iteration budget (issue #16; deterministic, as the ACC's below): with the MPC's bounds
  # equal to the monitor's (ecu/calib/limits.py) the ISO 3888-1 course at 80 km/h, default
  # calibration, took p50 10 / p99 300 / max 315 iterations per 8-cycle window (ADAS_Diag
  # page 7; 2560 of 4000 when the monitor clipped). At the budget the iterate is used only
  # if it is nearly feasible (accept_max_iter_residual below; it is then projected exactly
  # onto the bounds), else the monitor sends the shifted previous solution.
  max_iter: 400
  rho: 0.1
  sigma: 1.0e-6
  alpha: 1.6
  adaptive_rho: true
  adaptive_rho_interval: 25
  scaling: 0
  check_termination: 5
  check_dualgap: false
  polishing: false
  # At max_iter the iterate is accepted when its primal residual is at most this (the QP's
  # scaled units, INPUT_SCALE: 1 rad of steering wheel, 1000 N m), i.e. 0.06 deg / 1 N m of
  # constraint violation before the exact projection, inside the Clarabel agreement of issue
  # #16 (0.1 deg / 5 N m). Measured: the process's first solve (cold, 0.5 m off the plan at
  # 20 m/s) needs 530 iterations; its iterate at 400 (residual 4.3e-4) projects onto the
  # converged first input exactly (tests/test_ecu_app.py latency test).
  accept_max_iter_residual: 1.0e-3

reference:
  march_speed_floor_mps: 0.1      # marching along the plan in time never stalls

# Output monitor: its own limits, applied to every command whatever produced it.
monitor:
  steer_wheel_angle_max_deg: 150.0
  steer_wheel_rate_max_degps: 750.0      # 15 deg per 20 ms
  wheel_torque_min_nm: -3000.0
  wheel_torque_max_nm: 1600.0
  wheel_torque_rate_down_nmps: 25000.0   # 500 N m per 20 ms
  wheel_torque_rate_up_nmps: 15000.0     # 300 N m per 20 ms
  # ISO 11270 lane-keeping envelope (defaults). Scenarios that plan up to 0.5 g (paper T3/T4)
  # or a double lane change must raise these in their own configuration.
  lateral_accel_max_mps2: 3.0
  lateral_jerk_max_mps3: 5.0
  envelope_speed_max_mps: 70.0           # envelope speed for a non-finite or larger speed
  # One set of limits (DESIGN sec. 9, issue #16; ecu/calib/limits.py): the MPC's steering-rate,
  # lateral-envelope and torque constraints and the planners' lateral jerk are these limits
  # times (1 - planning_margin). 2 %: the MPC projects its solution onto its own bounds (the
  # QP's tolerance, ~4e-4 rad, would be 4 % of a 0.6 deg step at 30 m/s), so the margin only
  # covers rounding and the speed change of a shifted solution (< 1 % per 0.1 m/s at 20 m/s).
  planning_margin: 0.02

# Fallback chain: MPC -> previous solution shifted (up to max_shifted_steps cycles) ->
# pure-pursuit + P speed controller -> HOLD (steering held, gentle braking).
fallback:
  max_shifted_steps: 49           # up to the control horizon
  lookahead_time_s: 1.0           # pure-pursuit look-ahead distance = time * speed, clamped
  lookahead_min_m: 6.0
  lookahead_max_m: 40.0
  speed_gain_per_s: 0.8
  accel_min_mps2: -3.0
  accel_max_mps2: 1.5
  hold_decel_mps2: 2.0

actuation:
  engine_drag_compensation: true  # requests below the closed-throttle drag go to the brakes

# ACC MPC of the following mode (eqs. 29-33), ISO 15622 acceleration limits.
acc:
  sample_time_s: 0.02             # Table A1 Ts
  prediction_horizon: 100         # Table A1 np
  control_horizon: 100            # Table A1 nu
  time_headway_s: 2.0             # Table A1 tau_d
  standstill_gap_m: 3.0           # added to Lv at standstill (deviation: the paper has 0)
  headway_error_weight: 1.0       # w1, per m^2
  relative_speed_weight: 10.0     # w2, per (m/s)^2
  accel_weight: 10.0              # w3, per (m/s^2)^2
  jerk_weight: 0.0                # on (a_j - a_{j-1})^2 per (m/s^2)^2 (deviation, 0 = paper)
  accel_min_mps2: -2.9           # braking authority: the paper's T4/T5 minimum (ISO 15622 allows -3.5)
  accel_max_mps2: 2.0
  jerk_min_mps3: -5.0
  jerk_max_mps3: 2.5
  set_speed_gain_per_s: 0.5       # command capped by the cruise law a <= k (v_set - v_h)
  fallback_gap_gain_per_s2: 0.2   # used only if the QP fails: a = -k_d*dd + k_v*dv
  fallback_speed_gain_per_s: 0.8
  osqp:
    eps_abs: 1.0e-4
    eps_rel: 1.0e-4
    rho: 0.1
    sigma: 1.0e-6
    alpha: 1.6
    adaptive_rho: true
    adaptive_rho_interval: 25
    scaling: 0
    check_termination: 5
    check_dualgap: false
    polishing: false
    # iteration budget (benchmarks/bench_acc_budget.py): at 150 iterations the accepted
    # iterate's first command is within 0.06 m/s^2 of the exact QP solution on the T4 stream
    max_iter: 150
    accept_max_iter_residual: 0.05  # m/s^2 (bounds on a and on a_j - a_{j-1})
