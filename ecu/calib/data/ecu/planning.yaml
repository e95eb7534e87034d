# Planning-layer calibration (paper sec. 2 and 4.2). Schema: ecu/calib/planning_config.py.
# SI units. Every cost term is a Riemann sum of an integral over the planning window, so the
# weights do not depend on the number of points or their spacing.
planning:
  path:                          # path QP, eqs. 4-19 (ecu/planning/path.py)
    n_intervals: 100             # n: the QP has n + 1 offsets L_0..L_n
    horizon_m: 150.0             # window length ahead of the host (spacing 1.5 m)
    weights:                     # lambda_1..lambda_4 of eq. 19 (+ lambda_5, an extension)
      lane_keeping: 1.0          # B2 = integral (L - Ld)^2 ds            [m^3]
      length: 1.0                # S2 = sum |R_i+1 - R_i|^2 / ds (path length, eq. 7-9)
      curvature: 1.0e+5          # K2 = integral kappa_path^2 ds, kappa ~ k + k^2 L + L''  [1/m]
      heading: 1.0               # P2 = integral (dL/ds)^2 ds (eq. 17-18)  [m]
      peak_curvature: 1.0e+4     # extension (0 = the paper's four terms): horizon * max kappa^2
      # curvature/lane_keeping = 1e5 lets the path use its lane to smooth a bend (the
      # curvature ramps in over ~40 m instead of stepping); integral kappa^2 alone makes a
      # bell whose peak stays at the arc's curvature, the peak term flattens it: on the
      # R = 50 m bend the peak path curvature drops 3 % below the lane centre's (7 % below the
      # centreline's) at ~0.4 ms more solve time.
    lane_change_weights:         # while changing lanes / returning (Table 1 reference)
      lane_keeping: 1.0
      length: 1.0
      curvature: 3.0e+3          # smoothing length (l3/l1)^(1/4) ~ 7 m: the QP rounds the
      heading: 1.0               # ramp's corners with ~0.1 m overshoot of the target lane
      peak_curvature: 0.0
    edge_margin_m: 0.3           # kept from lane/road edges beyond half the vehicle width (0.2 let the host's corners leave the road at the T3 bend exit)
    obstacle_lateral_margin_m: 0.5       # lateral clearance to an obstacle's side
    # The corridor above (lane edges and obstacles, with their margins) is a soft constraint:
    # an exact L1 penalty (the path keeps it whenever doing so costs less than this per metre
    # of violation and metre of road, i.e. always but in a tight start) plus a small quadratic
    # term for the solver. Hard bounds are only the physical ones: the road edges and the
    # obstacles' sides (plus the hard margins below). With a hard corridor, a host at its edge
    # heading out with its curvature pinned made the QP stiff (bound multipliers 1e3-1e4
    # against ~10) and OSQP hit max_iter (clothoid_road, R = 60 m hairpin).
    corridor_violation_weight: 100.0           # [1/m^2]: 1 cm over 10 m costs 10
    corridor_violation_quadratic_weight: 1000.0  # [1/m^3]: 1 cm over 10 m costs 1e-3
    hard_edge_margin_m: 0.0      # hard bound: the host's footprint stays on the road
    hard_obstacle_margin_m: 0.1  # hard bound: lateral clearance to an obstacle's side
    obstacle_longitudinal_margin_m: 5.0  # added to half the two vehicles' lengths
    reentry_distance_m: 20.0     # a host outside its corridor is led back over this distance
    reentry_time_s: 2.0          # ... or over v_host * this if longer (40 m at 20 m/s)
    reentry_curvature_1pm: 0.01  # hard bounds only: room for a host heading out: dL^2 / (2 * this) ...
    reentry_max_excursion_m: 0.1 # ... at most this (more fed back into wider and wider exits)
    pin_heading: true            # spline slope D_0 from the host's heading to the road (eq. 17)
    pin_terminal_heading: true   # path parallel to the reference at the horizon end
    stitch_curvature: true       # new path starts with the previous plan's curvature (C2)
    stitch_max_offset_m: 0.5     # ... if the host is this close to the previous plan
    terminal_fraction: 0.25      # last quarter of the window ...
    terminal_weight_factor: 30.0 # ... with lambda_1 raised up to 30x (path ends on Ld)
    osqp:
      eps_abs: 1.0e-4            # offsets in m: 0.1 mm
      eps_rel: 1.0e-4
      max_iter: 4000
      rho: 1.0                   # best over straight/bend/re-entry/Test-1 cases (benchmark)
      sigma: 1.0e-6
      alpha: 1.6
      scaling: 10
      adaptive_rho: true
      adaptive_rho_interval: 25  # fixed interval (the time-based default is not reproducible)
      check_termination: 5
      check_dualgap: true        # OSQP's default: the duality gap is part of termination
      polishing: false
      accept_max_iter_residual: 0.0  # at max_iter the plan counts as failed

  speed:                         # free-driving speed plan, eqs. 20-28 (ecu/planning/speed.py)
    accel_max_mps2: 1.5          # comfort acceleration (paper Test 3: ax in [-2, 1.5])
    decel_max_mps2: 2.0          # comfort braking
    emergency_decel_mps2: 6.0    # start above the comfort envelope: QP may brake up to this;
                                 # above even this envelope: max-deceleration fallback profile
    lateral_accel_max_mps2: 4.9  # 0.5 g (paper Tests 3-4); a scenario may lower it (T5: 0.4 g)
    friction_usage: 0.8          # share of mu*g the friction circle (eq. 25) may use: the plant's
                                 # real grip with load transfer is below mu*g (1.0 slid off the mu 0.5 bend)
    speed_min_mps: 0.0
    reference_speed_mps: 20.0    # speed at which the cost weights are linearised
    weights:                     # epsilon_1, epsilon_2 of eq. 24
      speed_tracking: 1.0        # integral (v - v_max)^2 ds
      jerk: 20.0                 # integral jerk^2 dt
    obstacle_standoff_m: 8.0     # stop this far before a blocking obstacle (fallback path)
    stitch_max_speed_error_mps: 1.0   # first interval continues the previous plan's accel
    # lateral jerk of the path (issue #16, v^3 |dkappa/ds| <= the run's planned jerk): the MPC
    # and the monitor bound the jerk per 20 ms cycle, so the path's curvature rate is taken
    # over a short base, the distance driven in 0.25 s at the point's speed cap (>= 5 m/s):
    # long enough to see through the 1.5 m grid's ripple, short enough not to average a
    # course's transitions away (ISO 3888-1: 1 s let the plan enter at 20.5 m/s and leave the
    # road at 80-100 km/h; 0.25 s: 16.1 m/s, as the per-interval slope)
    lateral_jerk_window_s: 0.25
    lateral_jerk_base_speed_mps: 5.0
    osqp:
      eps_abs: 1.0e-4            # b = v^2 in m^2/s^2: ~0.001 m/s
      eps_rel: 1.0e-4
      max_iter: 4000
      rho: 0.1
      sigma: 1.0e-6
      alpha: 1.6
      scaling: 10
      adaptive_rho: true
      adaptive_rho_interval: 25
      check_termination: 5
      check_dualgap: true
      polishing: true
      accept_max_iter_residual: 0.0

  lane_change:                   # Table 1 profile (ecu/planning/lane_change.py)
    anchor_distance_m: 20.0      # the 20 m of Table 1 at both ends of the ramp
    min_distance_m: 60.0         # D_LC clamps
    max_distance_m: 100.0        # (200 m made the T4 lane change last 10 s at 15 m/s)
    min_duration_s: 3.0          # the ramp lasts at least this long at the host speed
    return_duration_s: 5.0       # D_RB = v_host * this (returning: no TTC to an obstacle ahead)

  scheduling:                    # ecu/planning/planner.py
    period_s: 0.1                # replanning period (and at once on a tactical event)
    worker: process              # process | thread | inline (see the benchmark for why)
    start_timeout_s: 20.0
    worker_nice: 5               # the worker yields the CPU to the 20 ms control task
