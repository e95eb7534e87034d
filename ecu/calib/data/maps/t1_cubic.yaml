# Paper Test 1 (sec. 5.1): path planners compared on a curved road whose centreline is a cubic
# polynomial. Host starts at the beginning of the road in the centre of the right lane
# (L = -2.0 m with our sign convention, L positive to the left); a static obstacle stands
# 100 m ahead in the same lane and the goal is 200 m ahead, also 2 m from the centreline.
# Lane width 4.0 m so that the lane centres are exactly the paper's 2 m from the centreline.
# The cubic y = 1.5e-3 x^2 - 4e-6 x^3 bends left (R ~ 333 m at the start), straightens at
# x = 125 m and bends right (R ~ 240 m at the end): an S-curve, 302.6 m of arc length.
name: t1_cubic
description: Paper Test 1, cubic centreline S-curve, two 4.0 m lanes
start: {x_m: 0.0, y_m: 0.0, heading_rad: 0.0}
lanes: {count: 2, width_m: 4.0}
speed_limit_mps: 20.0
friction: 0.9
sample_step_m: 0.5
segments:
  - type: cubic
    coefficients: [0.0, 0.0, 1.5e-3, -4.0e-6]   # c0, c1, c2, c3 of y = c0 + c1 x + c2 x^2 + c3 x^3
    x_start_m: 0.0
    x_end_m: 300.0
    label: cubic S-curve
