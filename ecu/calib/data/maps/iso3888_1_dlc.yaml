# ISO 3888-1 double lane change (the course of paper Test 2, ecu/calib/data/maps/t2_straight.yaml)
# after a 250 m approach: from 110 km/h the comfort braking of the speed plan (2 m/s^2) needs
# ~190 m to reach the course's speed, so the course-speed sweep (hil_tests/sweeps/dlc_speeds.yaml,
# issue #16) tests slowing down in time, not an emergency stop. Straight road, two 3.75 m lanes.
name: iso3888_1_dlc
description: ISO 3888-1 double lane change from s = 250 m (250 m approach, 500 m run-out)
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 3.75}
speed_limit_mps: 40.0            # the sweep's 110 km/h (30.6 m/s) must not be capped by the map
friction: 0.9
segments:
  - {type: straight, length_m: 250.0, label: approach}
  - {type: straight, length_m: 110.0, label: ISO 3888-1 course}
  - {type: straight, length_m: 500.0, label: run-out}
# ISO 3888-1 (DESIGN sec. 9): 15 m at 1.1b+0.25, 30 m, 25 m at 1.2b+0.25 offset 3.5 m, 25 m,
# 15 m at 1.3b+0.25; b = vehicle width (from the vehicle file). As t2_straight.yaml.
reference_path:
  label: ISO 3888-1 double lane change
  start_station_m: 250.0
  lane: 0
  gate_margin_m: 0.1               # the planned path keeps the body 0.1 m inside the cone lines
  sections:
    - {length_m: 15.0, offset_m: 0.0, gate: {vehicle_width_factor: 1.1, extra_width_m: 0.25}, label: "1 entry"}
    - {length_m: 30.0, label: "2 lane change"}
    - {length_m: 25.0, offset_m: 3.5, gate: {vehicle_width_factor: 1.2, extra_width_m: 0.25}, label: "3 offset lane"}
    - {length_m: 25.0, label: "4 lane change back"}
    - {length_m: 15.0, offset_m: 0.0, gate: {vehicle_width_factor: 1.3, extra_width_m: 0.25}, label: "5 exit"}
