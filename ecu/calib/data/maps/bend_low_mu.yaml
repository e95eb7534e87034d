# A 90-degree bend of R = 80 m on a low-friction surface (mu = 0.5 on the bend and its
# clothoid transitions, 0.9 on the straights). The curvature speed limit on the arc is
# sqrt(0.5 * 9.8 * 80) = 19.8 m/s, and the planner must brake before the low-mu zone.
name: bend_low_mu
description: straight, clothoid, 90 deg right arc R = 80 m on mu 0.5, clothoid, straight
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 25.0
friction: 0.9
segments:
  - {type: straight, length_m: 150.0}
  - {type: clothoid, length_m: 40.0, curvature_start_1pm: 0.0, curvature_end_1pm: -0.0125, friction: 0.5}
  - {type: arc, length_m: 85.66, radius_m: 80.0, direction: right, friction: 0.5}
  - {type: clothoid, length_m: 40.0, curvature_end_1pm: 0.0, friction: 0.5}
  - {type: straight, length_m: 150.0}
