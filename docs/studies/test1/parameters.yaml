# Effective parameters of this study run (python -m tools.study_test1 --config <this>)
study_test1:
  map_file: ecu/calib/data/maps/t1_cubic.yaml
  planning_file: ecu/calib/data/ecu/planning.yaml
  vehicle_file: ecu/calib/data/vehicles/e_class_sedan.yaml
  start_station_m: 0.0
  start_offset_m: -2.0
  goal_station_m: 200.0
  goal_offset_m: -2.0
  host_speed_mps: 20.0
  obstacles:
  - station_m: 100.0
    offset_m: -2.0
    length_m: 5.0
    width_m: 1.9
  runs: 50
  base_seed: 0
  curvature_step_m: 0.5
  elastic_band:
    node_spacing_m: 1.0
    tension: 1.0
    obstacle_gain: 0.02
    obstacle_influence_m: 2.0
    edge_gain: 0.02
    edge_influence_m: 0.5
    map_cell_station_m: 0.25
    map_cell_offset_m: 0.05
    map_margin_m: 10.0
    max_iterations: 200
    force_tolerance: 1.0e-08
    step_tolerance_m: 1.0e-06
    initial_pseudo_time: 1.0
    check_step_m: 0.1
  harmonic_potential:
    cell_station_m: 0.5
    cell_offset_m: 0.1
    longitudinal_stretch: 20.0
    streamline_step_m: 0.25
    max_path_length_factor: 3.0
  rrt:
    step_m: 4.0
    max_curvature_1pm: 0.02
    max_heading_deg: 12.0
    goal_bias: 0.1
    max_iterations: 30000
    goal_connect_distance_m: 30.0
    collision_step_m: 0.25
    output_step_m: 0.5
    max_refinements: 50
    shortcut: true
  sensitivity:
    harmonic_longitudinal_stretch:
    - 1.0
    - 5.0
    - 10.0
    - 20.0
    - 40.0
    elastic_band_obstacle_gain:
    - 0.0005
    - 0.005
    - 0.02
    - 0.1
    - 0.5
    elastic_band_obstacle_influence_m:
    - 0.5
    - 1.0
    - 2.0
    - 4.0
    rrt_max_curvature_1pm:
    - 0.005
    - 0.01
    - 0.02
    - 0.05
    rrt_runs: 20
    qp_curvature_weight_factor:
    - 0.01
    - 0.1
    - 1.0
    - 10.0
    - 100.0
