# Issue #17: the Euro NCAP AEB Car-to-Car Rear grid (Euro NCAP AEB C2C test protocol): CCRs
# (stationary target) at 10-80 km/h in 10 km/h steps; CCRm (target at 20 km/h) at 30-80 km/h;
# CCRb (both at 50 km/h, gap 12 or 40 m, target braking at 2 or 6 m/s^2 to a stop from t = 2 s);
# full overlap (target in the host's lane centre). Each case starts at TTC 6 s (CCRs, CCRm) and
# the host is driven at the test speed without path/speed planning (the base's
# ``planning: false``), so only collision mitigation brakes (bases/ncap_ccr.yaml).
# Goal (issue #17): every CCRs and CCRm case up to 50 km/h and every CCRb case avoided; above
# that the impact speed reduced (docs/grids.md: the criterion and the results).
name: ncap_ccr
description: Euro NCAP AEB Car-to-Car Rear grid (CCRs, CCRm, CCRb), collision mitigation only
base: bases/ncap_ccr.yaml
parameters:
  zip:
    - name: test
      path: description
      values: ['CCRs', 'CCRs', 'CCRs', 'CCRs', 'CCRs', 'CCRs', 'CCRs', 'CCRs', 'CCRm', 'CCRm', 'CCRm', 'CCRm', 'CCRm', 'CCRm', 'CCRb -2 m/s2 12 m', 'CCRb -2 m/s2 40 m', 'CCRb -6 m/s2 12 m', 'CCRb -6 m/s2 40 m']
    - name: host_speed_mps         # the test speed (and the ECU's speed limit)
      path: [host.speed_mps, ecu.desired_speed_mps]
      values: [2.778, 5.556, 8.333, 11.111, 13.889, 16.667, 19.444, 22.222, 8.333, 11.111, 13.889, 16.667, 19.444, 22.222, 13.889, 13.889, 13.889, 13.889]
    - name: target_speed_mps
      path: "traffic[0].speed_mps"
      values: [0, 0, 0, 0, 0, 0, 0, 0, 5.556, 5.556, 5.556, 5.556, 5.556, 5.556, 13.889, 13.889, 13.889, 13.889]
    - name: gap_m                  # CCRs/CCRm: TTC 6 s; CCRb: the protocol's gap
      path: "traffic[0].gap_m"
      values: [16.7, 33.3, 50, 66.7, 83.3, 100, 116.7, 133.3, 16.7, 33.3, 50, 66.7, 83.3, 100, 12, 40, 12, 40]
    - name: target_decel_mps2      # CCRb only (the others never trigger it)
      path: "traffic[0].speed_profile[0].accel_mps2"
      values: [2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 2, 6, 6]
      also:
        "traffic[0].speed_profile[0].trigger.time_s": [100, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100, 100, 2, 2, 2, 2]
        duration_s: [9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 9, 12, 12, 12, 12]
summary: {rows: test, columns: host_speed_mps, value: impact_speed_mps}
kpis: [impact_speed_mps, min_gap_m, min_ttc_s, ax_min_mps2, aeb_activations, fcw_time_s, final_speed_mps]
