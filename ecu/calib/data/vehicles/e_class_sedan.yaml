# Vehicle calibration: the E-class sedan of Cao et al. 2018 (Table A1 parameters, Table A2
# configuration). ONE file for both sides of the bus, the way a real calibration is shared:
#   - the ECU builds its 5-DOF prediction model (eqs. 35-45) and its throttle map (eq. 53)
#     from the sections below;
#   - plant_sim builds its two-track vehicle, powertrain and actuators from the same sections
#     plus the plant-only `plant` section.
# SI units throughout (angles in rad unless the key says _deg).
name: e_class_sedan
gravity_mps2: 9.80            # Table A1

chassis:
  mass_kg: 1800.0             # Table A1 m
  yaw_inertia_kgm2: 3200.0    # Table A1 Iz
  cog_to_front_axle_m: 1.40   # Table A1 a
  cog_to_rear_axle_m: 1.65    # Table A1 b
  length_m: 5.0               # Table A1 Lv
  width_m: 1.85               # E-class body width (ISO 3888-1 uses it for the cone lanes)
  cog_height_m: 0.55
  track_front_m: 1.60
  track_rear_m: 1.60
  roll_stiffness_front_share: 0.55   # front share of total roll stiffness (load transfer split)

wheels:
  effective_radius_m: 0.36    # Table A1 rw (225/60 R18)
  front_inertia_kgm2: 2.9     # Table A1 Jwf (per axle in the single-track model)
  rear_inertia_kgm2: 2.9      # Table A1 Jwr

tyre_single_track:            # Table A1, pure-slip Magic Formula of eq. 37 (ECU model)
  Bx: 16.480
  Cx: 1.217
  By: -11.270                 # negative: alpha of eq. 41 is positive for a negative force
  Cy: 1.452

road_friction_nominal: 0.9    # Table A1 mu

steering:
  ratio: 18.0                 # Table A1 G, steering-wheel angle / road-wheel angle

aero:
  air_density_kgpm3: 1.206    # Table A1 rho
  frontal_area_m2: 2.2        # Table A1 Ad
  drag_coefficient: 0.30
  lift_coefficient: 0.18      # Table A1 Cz (down-force, eq. 39)
  downforce_front_share: 0.4  # Table A1 epsilon (wind drag-down force distribution)

resistance:
  rolling_coefficient: 0.012

brakes:
  front_share: 0.5            # Table A1 tau, braking torque distribution factor (eq. 36)
  max_total_torque_nm: 6000.0 # all four wheels together

powertrain:
  layout: rear_wheel_drive    # Table A2
  differential_ratio: 4.1     # Table A2 / Table A1 ig (the paper's i0 in eq. 53)
  driveline_efficiency: 0.95  # Table A1 eta
  gear_ratios: [3.59, 2.19, 1.41, 1.00, 0.83]   # 5-speed automatic (Table A2)
  engine:
    max_power_kw: 150.0       # Table A2
    idle_rpm: 750.0           # Table A2
    max_rpm: 6500.0
    inertia_kgm2: 0.20
    # Engine map: steady-state brake torque [N m] over throttle position [0..1] x speed [rpm].
    # Row 0 (closed throttle) is the motoring/drag torque. Torque rises strictly with throttle
    # at every speed, so the ECU can invert it (eq. 53). Peak power 150 kW near 5000-5500 rpm.
    map:
      rpm: [750, 1000, 1500, 2000, 2500, 3000, 3500, 4000, 4500, 5000, 5500, 6000, 6500]
      throttle: [0, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1]
      torque_nm:  # rows: throttle, columns: rpm
        - [-16.5, -18.0, -21.0, -24.0, -27.0, -30.0, -33.0, -36.0, -39.0, -42.0, -45.0, -48.0, -51.0]  # throttle 0
        - [-5.1, -3.2, 0.7, 3.0, 3.1, 2.9, 2.7, 2.3, 1.2, -2.0, -5.7, -10.9, -17.3]  # throttle 0.05
        - [6.2, 11.3, 22.0, 29.1, 32.0, 34.2, 36.4, 38.1, 38.5, 35.0, 30.3, 22.7, 13.0]  # throttle 0.1
        - [28.3, 39.7, 62.8, 78.6, 86.2, 92.1, 97.9, 102.8, 105.0, 99.8, 92.7, 80.3, 64.2]  # throttle 0.2
        - [49.8, 67.0, 101.3, 124.5, 135.4, 143.7, 151.7, 158.2, 160.9, 153.4, 143.3, 126.1, 104.1]  # throttle 0.3
        - [70.5, 93.1, 137.3, 166.5, 179.5, 189.0, 197.8, 204.7, 206.8, 196.3, 182.9, 161.2, 134.0]  # throttle 0.4
        - [90.5, 117.9, 170.7, 204.4, 218.2, 227.7, 236.3, 242.6, 243.2, 229.5, 212.8, 187.0, 155.5]  # throttle 0.5
        - [109.6, 141.2, 201.1, 237.8, 251.4, 259.9, 267.4, 272.2, 270.7, 254.0, 234.1, 204.9, 169.9]  # throttle 0.6
        - [127.6, 162.8, 228.2, 266.5, 278.8, 285.4, 291.0, 293.9, 290.2, 270.6, 248.1, 216.1, 178.6]  # throttle 0.7
        - [144.3, 182.2, 251.4, 289.8, 299.9, 304.2, 307.5, 308.2, 302.5, 280.5, 256.0, 222.2, 183.1]  # throttle 0.8
        - [159.0, 198.8, 269.6, 306.8, 314.1, 315.8, 317.0, 315.9, 308.6, 285.1, 259.4, 224.6, 184.8]  # throttle 0.9
        - [170.0, 210.0, 280.0, 315.0, 320.0, 320.0, 320.0, 318.0, 310.0, 286.0, 260.0, 225.0, 185.0]  # throttle 1

# ---------------------------------------------------------------------------------------------
# Plant-only parameters (plant_sim; schema plant_sim/plant_config.py). The ECU never reads
# this section: it is the "real car" the ECU does not know exactly.
# ---------------------------------------------------------------------------------------------
plant:
  step_s: 0.001               # integration step (1 kHz, semi-implicit; see plant_sim/vehicle.py)
  # Magic Formula (Pacejka 2002 form, simplified: no camber, no shifts) of a 225/60 R18 on dry
  # asphalt, per tyre. Chosen to agree with the ECU's Table A1 MF at small slip:
  #   lateral: K_y = pKy1 Fz0 sin(2 atan(Fz/(pKy2 Fz0))) gives 75.6 kN/rad per front tyre at
  #   its static 4771 N (ECU: Fz Cy |By| = 78.1 kN/rad, -3 %) and 68.4 kN/rad per rear tyre at
  #   4049 N (ECU 66.2 kN/rad, +3 %): degressive with load, so lateral load transfer costs
  #   axle grip (the ECU model has none of that).
  #   longitudinal: K_x ~ 20 Fz (ECU Bx Cx = 20.06 Fz); peak slip ~0.11 (ECU ~0.19).
  #   peak friction coefficient (pD1 + pD2 dfz) <= 1 at every load: the road's mu bounds the
  #   tyre (0.98 mu longitudinally and 0.95 mu laterally at Fz0, falling with load).
  tyres:
    front: &tyre_225_60_r18
      nominal_load_n: 4500.0
      pCx1: 1.60
      pDx1: 0.98
      pDx2: -0.02
      pEx1: 0.10
      pEx2: 0.0
      pKx1: 20.0
      pKx2: 0.0
      pKx3: -0.10
      pCy1: 1.45
      pDy1: 0.95
      pDy2: -0.05
      pEy1: -0.20
      pEy2: 0.0
      pKy1: 20.3
      pKy2: 2.0
      rBx1: 13.0              # combined slip: G_x(alpha) ~0.5 at 7 deg
      rBx2: 9.7
      rCx1: 1.0
      rBy1: 10.6              # combined slip: G_y(kappa) ~0.7 at kappa 0.1
      rBy2: 7.8
      rCy1: 1.0
      relaxation_length_long_m: 0.20
      relaxation_length_lat_m: 0.45
    rear: *tyre_225_60_r18
  low_speed:                  # slip damping below threshold (no standstill singularity)
    threshold_mps: 2.0
    damping_ratio_long: 1.0
    damping_ratio_lat: 1.0
  suspension:                 # quasi-static load transfer, first-order lag (roll/pitch modes)
    roll_centre_height_front_m: 0.06
    roll_centre_height_rear_m: 0.10
    load_transfer_time_constant_s: 0.06
    roll_gradient_rad_per_mps2: 0.0071    # 4 deg/g
    pitch_gradient_rad_per_mps2: 0.0027   # 1.5 deg/g
  eps:                        # steering-wheel angle servo
    delay_s: 0.02
    time_constant_s: 0.04
    rate_limit_deg_per_s: 400.0
    max_angle_deg: 480.0
  idle_control:               # PI on engine speed below idle_rpm, adds throttle
    kp_per_rpm: 0.0005
    ki_per_rpm_s: 0.002
    max_throttle: 0.30
  gearbox:                    # 5-speed automatic: shift speeds [km/h] over throttle
    throttle: [0.0, 0.25, 0.5, 0.75, 1.0]
    upshift_speed_kph:
      - [15, 20, 30, 42, 55]        # 1 -> 2
      - [28, 38, 55, 72, 90]        # 2 -> 3
      - [42, 55, 80, 105, 138]      # 3 -> 4
      - [58, 72, 100, 130, 185]     # 4 -> 5
    downshift_speed_kph:
      - [8, 10, 15, 25, 38]         # 2 -> 1
      - [18, 24, 35, 50, 65]        # 3 -> 2
      - [30, 40, 55, 75, 105]       # 4 -> 3
      - [45, 55, 75, 100, 145]      # 5 -> 4
    shift_time_s: 0.35
    min_time_in_gear_s: 0.5
  converter:                  # launch device: torque converter (stall ~ 2300 rpm at WOT)
    speed_ratio: [0.0, 0.2, 0.4, 0.6, 0.8, 0.85, 0.9, 0.95]
    k_factor_rpm_per_sqrt_nm: [150, 151, 153, 158, 175, 190, 225, 320]
    torque_ratio: [2.0, 1.8, 1.58, 1.37, 1.13, 1.05, 1.0, 1.0]
  lockup:
    min_gear: 3
    engage_speed_kph: 50.0
    release_speed_kph: 40.0
    max_torque_nm: 500.0
    engage_time_s: 0.5
    release_brake_torque_nm: 1500.0   # open the lock-up under hard braking
  traction_control:           # ASR: engine torque cut on rear-wheel slip (the car has ESP)
    enabled: true
    slip_on: 0.14
    slip_off: 0.09
    cut_rate_per_s: 6.0
    restore_rate_per_s: 2.0
    min_speed_mps: 1.0                # slip reference floor (slip = (omega r - v) / max(v, this))
  brake_actuator:             # total brake torque request -> wheel torques (split: brakes.front_share)
    delay_s: 0.02
    time_constant_s: 0.05
    build_rate_nmps: 60000.0          # full pressure (6000 N m) no sooner than 100 ms: a step to
                                      # full reaches 90 % at 150 ms and 95 % at 185 ms (the
                                      # 150-200 ms build-up of a hydraulic brake with ESP pump)
    standstill_speed_mps: 0.05
    hold_torque_nm: 2500.0            # standstill hold (brake request at standstill, or disabled)
    hold_release_throttle: 0.05
  abs:                        # per-wheel slip thresholds (slip = (omega r - v) / v)
    slip_release: 0.15
    slip_reapply: 0.06
    dump_rate_per_s: 12.0
    apply_rate_per_s: 4.0
    min_speed_mps: 2.5
  safe_stop:                  # command loss: hold steering, ramp out drive, brake at 2 m/s^2
    decel_mps2: 2.0
    drive_ramp_time_s: 0.5
    kp: 1.0                           # brake feedback on the deceleration error
    ki_per_s: 2.0
