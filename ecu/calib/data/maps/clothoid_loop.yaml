# A long winding road of clothoids and arcs (~1.8 km) for soak tests and projection tests:
# left and right curves from R = 400 m down to R = 60 m, every curvature change through a
# clothoid (no curvature steps), a 150-degree hairpin (R = 60 m) and two reverse curves.
# The heading turns by ~600 deg in total; the road does not cross itself, but the legs around
# the hairpins come within ~70 m of each other (exercises the hinted projection).
name: clothoid_loop
description: winding road of clothoids and arcs, R 60-400 m, 1817 m, two lanes
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 27.0
friction: 0.9
segments:
  - {type: straight, length_m: 100.0}
  - {type: clothoid, length_m: 60.0, curvature_start_1pm: 0.0, curvature_end_1pm: 0.0025}
  - {type: arc, length_m: 150.0, curvature_1pm: 0.0025}
  - {type: clothoid, length_m: 80.0, curvature_end_1pm: -0.005}
  - {type: arc, length_m: 120.0, radius_m: 200.0, direction: right}
  - {type: clothoid, length_m: 60.0, curvature_end_1pm: 0.0}
  - {type: straight, length_m: 80.0}
  - {type: clothoid, length_m: 50.0, curvature_end_1pm: 0.016667}
  - {type: arc, angle_deg: 150.0, radius_m: 60.0, direction: left, speed_limit_mps: 16.0}
  - {type: clothoid, length_m: 50.0, curvature_end_1pm: 0.0}
  - {type: straight, length_m: 150.0}
  - {type: clothoid, length_m: 70.0, curvature_end_1pm: -0.008}
  - {type: arc, length_m: 250.0, radius_m: 125.0, direction: right}
  - {type: clothoid, length_m: 70.0, curvature_end_1pm: 0.0}
  - {type: straight, length_m: 60.0}
  - {type: clothoid, length_m: 60.0, curvature_end_1pm: 0.01}
  - {type: arc, length_m: 90.0, radius_m: 100.0, direction: left}
  - {type: clothoid, length_m: 60.0, curvature_end_1pm: 0.0}
  - {type: straight, length_m: 100.0}
