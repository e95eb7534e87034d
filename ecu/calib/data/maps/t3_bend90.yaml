# Paper Test 3 (sec. 5.3): lane keeping on a challenging course, a 90-degree bend of radius
# 50 m (centreline) between two straights, ~250 m in total, v <= 25 m/s, ay <= 0.5 g.
name: t3_bend90
description: 100 m straight, 90 deg left arc R = 50 m, 71.46 m straight (250 m), two lanes
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 25.0
friction: 0.9
segments:
  - {type: straight, length_m: 100.0, label: approach}
  - {type: arc, angle_deg: 90.0, radius_m: 50.0, direction: left, label: bend}
  - {type: straight, length_m: 71.46, label: exit}
