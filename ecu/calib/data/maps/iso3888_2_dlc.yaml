# ISO 3888-2:2011 obstacle avoidance ("moose test") course after a 250 m approach (as
# iso3888_1_dlc.yaml; issue #16). Track (ISO 3888-2 sec. 4.1, Table 1; total length 61 m):
#   section 1: 12 m, width 1.1b + 0.25      (entry lane)
#   section 2: 13.5 m                       (lane change)
#   section 3: 11 m, width b + 1            (its right cone line 1 m left of section 1's left one)
#   section 4: 12.5 m                       (lane change back)
#   section 5: 12 m, width 1.3b + 0.25, at least 3 m (right cone line on section 1's)
# b = vehicle width. The map gives gate centres as offsets, so they are worked out here for the
# E-class's b = 1.85 m (ecu/calib/data/vehicles/e_class_sedan.yaml): section 1 half width
# 1.1425 m; section 3's right line at 1.1425 + 1.0 = 2.1425 m, half width 1.425 m: centre
# 3.5675 m; section 5 is 3.0 m wide (1.3b + 0.25 = 2.655 m < 3 m), right line at -1.1425 m:
# centre 0.3575 m. The widths themselves follow the vehicle file (factor x b + extra); the
# alignment of section 5 with section 1's right line is our reading of the standard's figure.
name: iso3888_2_dlc
description: ISO 3888-2 obstacle avoidance course from s = 250 m (250 m approach, 500 m run-out)
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 40.0
friction: 0.9
segments:
  - {type: straight, length_m: 250.0, label: approach}
  - {type: straight, length_m: 61.0, label: ISO 3888-2 course}
  - {type: straight, length_m: 500.0, label: run-out}
reference_path:
  label: ISO 3888-2 obstacle avoidance
  start_station_m: 250.0
  lane: 0
  gate_margin_m: 0.1
  sections:
    - {length_m: 12.0, offset_m: 0.0, gate: {vehicle_width_factor: 1.1, extra_width_m: 0.25}, label: "1 entry"}
    - {length_m: 13.5, label: "2 lane change"}
    - {length_m: 11.0, offset_m: 3.5675, gate: {vehicle_width_factor: 1.0, extra_width_m: 1.0}, label: "3 avoidance lane"}
    - {length_m: 12.5, label: "4 lane change back"}
    - {length_m: 12.0, offset_m: 0.3575, gate: {vehicle_width_factor: 0.0, extra_width_m: 3.0}, label: "5 exit (3 m minimum)"}
