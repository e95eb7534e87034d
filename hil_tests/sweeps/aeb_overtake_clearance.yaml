# Issue #17 (no false activation): overtakes that pass a slower car in the adjacent lane at
# 1.0-1.5 m lateral clearance. Paper Test 4's overtake (t4_overtake_straight) on narrower lanes:
# both cars (1.85 m wide) on their lane centres are a lane width apart, so the clearance between
# the bodies while passing is the lane width - 1.85 m: 2.85, 3.10 and 3.35 m lanes give 1.0,
# 1.25 and 1.5 m. (Moving the slower car off its lane centre instead made the planner refuse
# the lane change and stop behind it: a planning matter, not this sweep's.) Collision
# mitigation must neither brake nor warn for the car being overtaken: it is beside the
# planned path, not in it.
name: aeb_overtake_clearance
description: overtakes passing a slower car at 1.0-1.5 m lateral clearance (no AEB, no FCW)
base: t4_overtake_straight
checks:
  collision: false
  tactical_sequence: [FOLLOW, LANE_CHANGE, LANE_KEEP_PASS, RETURN_BACK, LANE_KEEP]
  aeb_activations: {max: 0}        # no braking intervention for the overtaken car
  fcw_time_s: {max: 0}             # and no warning either
parameters:
  grid:
    - name: lane_width_m           # clearance = width - 1.85 m: 1.0, 1.25, 1.5 m
      path: map.lanes.width_m
      values: [2.85, 3.1, 3.35]
    - name: slower_speed_mps
      path: "traffic[0].speed_mps"
      values: [12.0, 15.0]
summary: {rows: slower_speed_mps, columns: lane_width_m, value: status}
kpis: [aeb_activations, fcw_time_s, min_clearance_m, min_ttc_s, min_gap_m]
