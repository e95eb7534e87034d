# The bundled lockstep suite as a sweep: every bundled scenario that runs in lockstep (those
# without realtime faults, hil_tests.runner.run_mode), each as it is (its own checks and known
# failures). tests/test_sweep.py keeps this list equal to the bundled lockstep scenarios.
name: bundled_lockstep
description: every bundled lockstep scenario, as hil run runs it
base: t3_lane_keep_bend90
parameters:
  grid:
    - name: scenario
      path: base
      values:
        - acc_lead_brakes_to_stop
        - bend_low_mu
        - clothoid_road
        - cut_in
        - fault_bitflip_powertrain
        - fault_delay_localisation
        - fault_drop_imu
        - fault_duplicate_wheel_speeds
        - fault_forged_sync
        - fault_infeasible_qp
        - fault_loc_off_map
        - fault_nan_wheel_speed
        - fault_out_of_range_steering
        - fault_reorder_imu
        - fault_silence_radar
        - fault_silence_steering_sensor
        - fault_spoof_enabled_commands
        - fault_spoof_steer_command
        - fault_wrong_dlc_brake
        - overtake_aborted
        - t2_dlc_linear_mpc_2dof
        - t2_dlc_ltv_mpc
        - t2_dlc_ltv_mpc_planning
        - t2_dlc_macadam_preview
        - t3_lane_keep_bend90
        - t4_overtake_straight
        - t5_overtake_curved
kpis: [min_gap_m, lane_deviation_max_m, plan_tracking_error_max_m, max_abs_ay_mps2,
       monitor_interventions, planner_failures]
