# Issue #18 (surround sensing): the cut-in at several gaps and speed differences. The host
# drives at 22 m/s in lane 0; the vehicle in lane 1 (starting 25 m ahead) changes into lane 0
# over 2.5 s once the host's front bumper is within host_gap_m of its rear, at 2, 4 or 8 m/s
# below the host's speed. The checks are the bundled cut-in's (with its known failures).
name: cut_in_grid
description: cut-in at trigger gaps 8/15/25 m x speed differences 2/4/8 m/s (host 22 m/s)
base: cut_in
parameters:
  grid:
    - name: cut_in_gap_m
      path: "traffic[0].lane_changes[0].trigger.host_gap_m"
      values: [8.0, 15.0, 25.0]
    - name: cutter_speed_mps       # host 22 m/s: speed differences 2, 4 and 8 m/s
      path: "traffic[0].speed_mps"
      values: [20.0, 18.0, 14.0]
summary: {rows: cut_in_gap_m, columns: cutter_speed_mps, value: status}
kpis: [min_gap_m, min_ttc_s, min_time_headway_s, ax_min_mps2, jerk_long_max_mps3,
       plan_tracking_error_max_m]
