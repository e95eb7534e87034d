# Paper Test 4 (sec. 5.4): overtaking a vehicle at 15 m/s on a 450 m straight road, plus a
# 150 m run-out: our overtake (slow down, change lanes, pass by D = 20 m, return) ends a little
# beyond 450 m, and the planner's 150 m window must lie on the map.
name: t4_straight
description: 450 m straight (paper Test 4) and a 150 m run-out, two 3.75 m lanes
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 25.0
friction: 0.9
segments:
  - {type: straight, length_m: 450.0, label: test course}
  - {type: straight, length_m: 150.0, label: run-out}
