# Issue #17 (collision mitigation): a Euro NCAP CCRb-like grid. Host and lead drive at the same
# speed (50 and 72 km/h) with a gap of 12 or 40 m; at t = 1 s (the ECU engaged, the gap still
# the initial one) the lead brakes to standstill at 2 or 6 m/s^2 (Euro NCAP CCRb: 50 km/h,
# 12/40 m, 2/6 m/s^2). Each case runs with the ACC's braking authority of today's calibration
# (control.acc.accel_min_mps2 = -2.9 m/s^2) and with -6 m/s^2 (ecu.calibration, i.e. ecu --set;
# the LTV-MPC's wheel-torque bounds and the monitor stay as calibrated). The checks are collision mitigation's, not ACC comfort's: no collision (a
# default check), stopped at least 2 m behind, standstill at the end.
name: ccr_lead_braking
description: CCRb-like lead braking grid, host speed x gap x lead deceleration x braking authority
base: acc_lead_brakes_to_stop
set:
  "traffic[0].speed_profile[0].trigger": {time_s: 1.0}
checks:
  tactical_sequence: [FOLLOW]
  min_gap_m: {min: 2.0}            # stops behind the lead, >= 2 m bumper to bumper
  final_speed_mps: {max: 0.2}      # at standstill at the end
parameters:
  grid:
    - name: host_speed_mps         # 50 and 72 km/h; the lead's speed and the ECU's limit too
      path: [host.speed_mps, "traffic[0].speed_mps", ecu.desired_speed_mps]
      values: [13.889, 20.0]
    - name: acc_accel_min_mps2     # the ACC's braking authority
      path: ecu.calibration.control.acc.accel_min_mps2
      values: [-2.9, -6.0]
    - name: gap_m
      path: "traffic[0].gap_m"
      values: [12.0, 40.0]
    - name: lead_decel_mps2
      path: "traffic[0].speed_profile[0].accel_mps2"
      values: [2.0, 6.0]
summary: {rows: lead_decel_mps2, columns: gap_m, value: status}
kpis: [min_gap_m, min_ttc_s, impact_speed_mps, ax_min_mps2, final_speed_mps]
