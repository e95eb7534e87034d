# Issue #16 (limits): the ISO 3888-1 double lane change (paper Test 2's course, LTV-MPC) at
# 60 to 120 km/h, with and without path planning. Each speed sets the host's initial speed and
# the ECU's speed limit (constant speed through the course, as in the paper); its bounds follow
# (max: +0.5 m/s, the ECU's tolerance; min: -5 %, the speed is held), and the run is as long as
# 240 m of road at that speed takes (the course ends at s = 210 m).
name: limits_dlc_speeds
description: ISO 3888-1 double lane change at 60..120 km/h, LTV-MPC, with and without planning
base: t2_dlc_ltv_mpc
set:
  map.speed_limit_mps: 40.0        # the map's 25 m/s would cap the ECU below the test speeds
parameters:
  grid:
    - name: planning
      path: ecu.planning
      values: [false, true]
    - name: speed_mps              # 60, 72, 84, 96, 108, 120 km/h
      path: [host.speed_mps, ecu.desired_speed_mps]
      values: [16.667, 20.0, 23.333, 26.667, 30.0, 33.333]
      also:
        checks.max_speed_mps.max: [17.167, 20.5, 23.833, 27.167, 30.5, 33.833]
        checks.min_speed_mps.min: [15.834, 19.0, 22.166, 25.334, 28.5, 31.666]
        duration_s: [15.4, 13.0, 11.3, 10.0, 9.0, 8.2]
summary: {rows: speed_mps, columns: planning, value: status}
kpis: [cone_gates_hit, max_gate_excursion_m, max_abs_ay_mps2, monitor_interventions,
       min_speed_mps, max_speed_mps]
