# Issue #16 (Done means): the ISO 3888-1 double lane change and the ISO 3888-2 obstacle
# avoidance course at 40 to 110 km/h in 10 km/h steps, with the shipped default calibration
# and the full stack (LTV-MPC, path and speed planning, ISO 11270 limits). Each speed is the
# host's initial speed and the ECU's set speed; the course starts 240 m ahead of the host
# (hil_tests/sweeps/dlc/*.yaml), and the ECU slows down for it by itself where the course
# cannot be driven within the limits at the set speed. Every run must pass every gate, stay on
# the road, with 0 monitor interventions; the course speed is the speed inside the course
# (min/max_speed_mps over its stations). Table: docs/dlc_speeds.md.
name: dlc_speeds
description: ISO 3888-1 and ISO 3888-2 at 40..110 km/h, default calibration, full stack
base: dlc/iso3888_1.yaml
parameters:
  grid:
    - name: course
      path: base
      values: [dlc/iso3888_1.yaml, dlc/iso3888_2.yaml]
    - name: speed_mps              # 40, 50, 60, 70, 80, 90, 100, 110 km/h
      path: [host.speed_mps, ecu.desired_speed_mps]
      values: [11.111, 13.889, 16.667, 19.444, 22.222, 25.0, 27.778, 30.556]
      also:
        checks.max_speed_mps.max: [11.611, 14.389, 17.167, 19.944, 22.722, 25.5, 28.278, 31.056]
summary: {rows: speed_mps, columns: course, value: status}
kpis: [cone_gates_hit, max_gate_excursion_m, min_speed_mps, max_speed_mps, max_abs_ay_mps2,
       jerk_lat_max_mps3, monitor_interventions, road_edge_margin_min_m, ax_min_mps2]
