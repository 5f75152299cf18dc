# twolink parameter file (ros__parameters form). Generated from the dataclass
# defaults in twolink_core (`twolink params`); a test keeps them equal.
# Units are SI, angles in radians. Override with --params-file or -p.
/**:
  ros__parameters:
    use_sim_time: false
    robot:
      arm:
        link1_length_m: 0.26
        link2_length_m: 0.23
        link_width_m: 0.03
        link_thickness_m: 0.01
        link_density_kg_m3: 2700.0
        elbow_motor_mass_kg: 0.2
        payload_mass_kg: 0.0
        gravity_m_s2: 9.8062
      motor:
        nominal_voltage_v: 12.0
        stall_torque_nm: 1.5
        stall_current_a: 5.0
        no_load_speed_rad_s: 10.471975511965976
        gear_ratio: 100.0
        rotor_inertia_kg_m2: 8.0e-07
      driver:
        supply_voltage_v: 12.0
        pwm_max_counts: 255
      encoder:
        counts_per_rev: 6533
        velocity_window_s: 0.01
      friction:
        model: stribeck
        joint1:
          fs_pos: 0.22941176470588234
          fc_pos: 0.14476470588235293
          fv_pos: 0.19379454835307253
          vs_pos: 0.030805061297699915
          fs_neg: 0.22352941176470587
          fc_neg: 0.14052941176470587
          fv_neg: 0.3036676314193363
          vs_neg: 0.0317649923862968
        joint2:
          fs_pos: 0.22941176470588234
          fc_pos: 0.14476470588235293
          fv_pos: 0.19379454835307253
          vs_pos: 0.030805061297699915
          fs_neg: 0.22352941176470587
          fc_neg: 0.14052941176470587
          fv_neg: 0.3036676314193363
          vs_neg: 0.0317649923862968
        lugre:
          sigma0_nm_rad: 2000.0
          sigma1_nm_s_rad: 2.0
        stick_velocity_rad_s: 1.0e-06
    timing:
      plant_rate_hz: 1000.0
      control_rate_hz: 1000.0
      trajectory_rate_hz: 1000.0
      mode: lockstep
      command_timeout_s: 0.25
      max_recorder_lag_steps: 200
      realtime_priority: 50
      lockstep_timeout_s: 2.0
      live_feed_hz: 0.0
    plant:
      initial_position_rad:
      - -1.5707963267948966
      - 0.0
      substeps: 1
      stop_after_s: 0.0
      autostart: true
      startup_settle_s: 0.5
      push_force_n:
      - 0.0
      - 0.0
      push_start_s: 0.0
      push_duration_s: 0.0
      max_tip_force_n: 20.0
    driver:
      backend: sim
      port: ''
      baudrate: 921600
      home_position_rad:
      - -1.5707963267948966
      - 0.0
      autostart: true
      reconnect_max_s: 1.0
      report_applied: false
    controller:
      mode: pid_friction
      joint1:
        p: 26.962719770862268
        i: 134.81359885431135
        d: 0.00013481359885431137
        u_clamp_max: 12.0
        u_clamp_min: -12.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
      joint2:
        p: 26.962719770862268
        i: 134.81359885431135
        d: 0.00013481359885431137
        u_clamp_max: 12.0
        u_clamp_min: -12.0
        antiwindup_strategy: back_calculation
        tracking_time_constant: 0.0
      compensator:
        velocity_source: hybrid
        dead_zone_rad_s: 0.1
        standstill_error_band_rad: 0.008726646259971648
        joint1:
          fs_pos: 1.8352941176470587
          fc_pos: 1.1581176470588235
          fv_pos: 2.696271977086227
          vs_pos: 0.030805061297699915
          fs_neg: 1.788235294117647
          fc_neg: 1.124235294117647
          fv_neg: 3.575256641616337
          vs_neg: 0.0317649923862968
        joint2:
          fs_pos: 1.8352941176470587
          fc_pos: 1.1581176470588235
          fv_pos: 2.696271977086227
          vs_pos: 0.030805061297699915
          fs_neg: 1.788235294117647
          fc_neg: 1.124235294117647
          fv_neg: 3.575256641616337
          vs_neg: 0.0317649923862968
      feedforward_gain: 1.0
      location: host
      device_watchdog_s: 1.0
      model_base_parameters: []
      observer_gain_per_s: 0.0
      observer_window_s: 0.08
      admittance:
        x:
          mass_kg: 1.5
          damping_n_s_per_m: 19.0
          stiffness_n_per_m: 60.0
        y:
          mass_kg: 1.5
          damping_n_s_per_m: 19.0
          stiffness_n_per_m: 60.0
        max_offset_m: 0.1
        max_force_n: 5.0
        force_threshold_n: 0.5
        singular_margin: 0.3
    trajectory:
      kind: step
      start_time_s: 0.0
      duration_s: 1.0
      lead_s: 0.0
      joint1:
        initial_rad: -1.5707963267948966
        target_rad: -0.5235987755982989
        amplitude_rad: 0.5235987755982988
        frequency_hz: 0.5
        offset_rad: -1.0471975511965979
        phase_rad: -1.5707963267948966
      joint2:
        initial_rad: 0.0
        target_rad: 1.0471975511965976
        amplitude_rad: 0.5235987755982988
        frequency_hz: 0.5
        offset_rad: 0.5235987755982988
        phase_rad: -1.5707963267948966
      position_limit_rad: 6.283185307179586
      velocity_limit_rad_s: 10.471975511965978
      tip_elbow: keep
      tip_speed_m_s: 0.1
      tip_singular_margin: 0.05
    recorder:
      output: ''
      topics: []
      regex: ''
      exclude_regex: ''
      max_bag_duration_s: 0.0
      max_bag_size_bytes: 0
      compression: none
      transforms: true
      tf_rate_hz: 100.0
      discovery_period_s: 0.1
      writer_process: true
    bench:
      joint: 1
      amplitude_counts: 255.0
      frequency_hz: 0.1
