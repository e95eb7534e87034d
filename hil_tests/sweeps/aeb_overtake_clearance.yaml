# Issue #17 (no false activation): overtakes that pass a slower car at 1.0-1.5 m lateral
# clearance. Paper Test 4's overtake (t4_overtake_straight) with the slower car driving off its
# lane centre towards the passing lane: on this road's 3.75 m lanes the host, on the left
# lane's centre (+1.875 m), passes a 1.85 m wide car at offset 0.025 - c with the clearance c
# between the bodies (both 1.85 m wide). Collision mitigation must neither brake nor warn for
# the car being overtaken (it is beside the planned path, not in it).
name: aeb_overtake_clearance
description: overtakes passing a slower car at 1.0-1.5 m lateral clearance (no AEB, no FCW)
base: t4_overtake_straight
set:
  "traffic[0].lane": null
checks:
  collision: false
  tactical_sequence: [FOLLOW, LANE_CHANGE, LANE_KEEP_PASS, RETURN_BACK, LANE_KEEP]
  aeb_activations: {max: 0}        # no braking intervention for the overtaken car
  fcw_time_s: {max: 0}             # and no warning either
parameters:
  grid:
    - name: slower_offset_m        # 0.025 - c: clearance c = 1.0, 1.25, 1.5 m body to body
      path: "traffic[0].offset_m"
      values: [-0.975, -1.225, -1.475]
    - name: slower_speed_mps
      path: "traffic[0].speed_mps"
      values: [12.0, 15.0]
summary: {rows: slower_speed_mps, columns: slower_offset_m, value: status}
kpis: [aeb_activations, fcw_time_s, min_clearance_m, min_ttc_s, min_gap_m]
