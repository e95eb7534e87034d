# Issue #17: the base of the Euro NCAP AEB Car-to-Car Rear grid (hil_tests/sweeps/ncap_ccr.yaml
# sets every case: CCRs, CCRm, CCRb). Kept out of hil_tests/scenarios/: it is a test of
# collision mitigation's intervention, not a bundled scenario (those never activate AEB).
# As in the protocol the host is driven at a constant test speed towards a target in its lane,
# full overlap, and no comfort function slows it: the ECU runs without path/speed planning
# (``planning: false``: the lane reference at the test speed, no following mode), so only
# collision mitigation (FCW + AEB) can avoid or mitigate the impact. This file alone is CCRs at
# 50 km/h (stationary target, TTC 6 s at the start).
name: ncap_ccr
description: Euro NCAP AEB C2C rear (base of the ncap_ccr sweep); alone CCRs at 50 km/h
map: ../../../ecu/calib/data/maps/t4_straight.yaml
vehicle: ../../../ecu/calib/data/vehicles/e_class_sedan.yaml
duration_s: 12
host: {station_m: 10.0, lane: 0, speed_mps: 13.889}
traffic:
  - name: target
    gap_m: 83.3                    # TTC 6 s at 50 km/h
    lane: 0
    speed_mps: 0.0
    speed_profile:                 # CCRb: the target brakes at t = 2 s (set by the sweep)
      - {trigger: {time_s: 100.0}, target_speed_mps: 0.0, accel_mps2: 2.0}
ecu:
  desired_speed_mps: 13.889
  planning: false
  overtaking: false
checks:
  collision: false
  min_gap_m: {min: 0.0}
  aeb_activations: {min: 1}        # the avoidance is collision mitigation's (no comfort braking)
  monitor_interventions: {max: 0}  # the stated AEB brake rate: the monitor does not clip AEB
