# Issue #19 (tracking): a 90 deg right bend (clothoid 40 m, arc, clothoid 40 m between two
# straights, the bundled bend_low_mu map) at radii 40, 80 and 160 m on friction 0.3, 0.5 and
# 0.9 (on the bend and its clothoids). Each radius sets the arc's length (90 deg in all: the
# clothoids turn 40 m / 2R each) and the clothoid's end curvature; each friction the bound on
# |ay| (0.9 mu g, the friction circle with a 10 % margin, as the bundled scenario's 4.41 for
# mu = 0.5). The exit straight is 250 m, so that no case reaches the end of the map.
name: tracking_bends
description: 90 deg bend at radii 40/80/160 m x friction 0.3/0.5/0.9
base: bend_low_mu
set:
  map.segments[4].length_m: 250.0
parameters:
  grid:
    - name: radius_m
      path: map.segments[2].radius_m
      values: [40.0, 80.0, 160.0]
      also:
        map.segments[2].length_m: [22.83, 85.66, 211.33]
        map.segments[1].curvature_end_1pm: [-0.025, -0.0125, -0.00625]
    - name: mu
      path: ["map.segments[1].friction", "map.segments[2].friction", "map.segments[3].friction"]
      values: [0.3, 0.5, 0.9]
      also:
        checks.max_abs_ay_mps2.max: [2.646, 4.41, 7.938]
summary: {rows: radius_m, columns: mu, value: status}
kpis: [lane_deviation_max_m, plan_tracking_error_max_m, max_abs_ay_mps2, min_speed_mps,
       planner_failures, monitor_interventions]
