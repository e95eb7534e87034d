# Paper Test 2 (sec. 5.2): double lane change at 20 m/s. The ISO 3888-1 course (15 m entry,
# 30 m transition, 25 m offset lane 3.5 m to the left, 25 m transition, 15 m exit = 110 m)
# starts 100 m after the road start; the road itself is a straight with two 3.75 m lanes (the
# offset lane is the left lane).
name: t2_straight
description: Straight road for the double lane change (ISO 3888-1 course from s = 100 m)
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 25.0
friction: 0.9
segments:
  - {type: straight, length_m: 100.0, label: approach}
  - {type: straight, length_m: 110.0, label: ISO 3888-1 course}
  - {type: straight, length_m: 190.0, label: run-out}
# ISO 3888-1 double lane change, b = vehicle width (from the vehicle file). Gate offsets are
# those of the gate centres from the centre of lane 0 (our choice: the 3.5 m lateral offset
# taken centre to centre). The original profile is piecewise linear through the gate centres.
reference_path:
  label: ISO 3888-1 double lane change
  start_station_m: 100.0
  lane: 0
  gate_margin_m: 0.1               # the planned path keeps the body 0.1 m inside the cone lines
  sections:
    - {length_m: 15.0, offset_m: 0.0, gate: {vehicle_width_factor: 1.1, extra_width_m: 0.25}, label: "1 entry"}
    - {length_m: 30.0, label: "2 lane change"}
    - {length_m: 25.0, offset_m: 3.5, gate: {vehicle_width_factor: 1.2, extra_width_m: 0.25}, label: "3 offset lane"}
    - {length_m: 25.0, label: "4 lane change back"}
    - {length_m: 15.0, offset_m: 0.0, gate: {vehicle_width_factor: 1.3, extra_width_m: 0.25}, label: "5 exit"}
