# Paper Test 5 (sec. 5.5): overtaking on a ~550 m curved road, v <= 20 m/s, ay <= 0.4 g.
# Clothoid entry and exit (curvature linear in s, no curvature step) around a 250 m arc:
# at 20 m/s the lateral acceleration on the arc is 1.6 m/s^2 (0.16 g).
name: t5_curved
description: straight, clothoid, left arc R = 250 m, clothoid, straight (550 m), two lanes
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 20.0
friction: 0.9
segments:
  - {type: straight, length_m: 40.0}
  - {type: clothoid, length_m: 70.0, curvature_start_1pm: 0.0, curvature_end_1pm: 0.004}
  - {type: arc, length_m: 330.0, radius_m: 250.0, direction: left}
  - {type: clothoid, length_m: 70.0, curvature_end_1pm: 0.0}   # starts at the arc's 0.004
  - {type: straight, length_m: 40.0}
