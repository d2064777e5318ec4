# The truer simulator (fly, explore, simulate, demo with --preset realistic): the flight preset's values,
# and a sensor and world model that is less kind than the ideal defaults. Calibrated so that simulated
# laser odometry drifts and scores like the real logs' (docs/results.md, "A truer simulator").
base: flight
sim:
  laser:
    noise_std_slope_m_per_m: 0.002          # std grows 2 mm per metre of range (3 cm at 10 m)
    noise_incidence_gain: 0.25              # and with 1 / cos(incidence): x1.7 at 75 deg
    surface_bias_std_m: 0.02                # each prism reads long or short by its own offset (colour, finish)
    floor_bias_std_m: 0.0                   # off: the simulated EKF starts from the true height (sim/config.py)
    dropout_grazing_cos_max: 0.1            # no return beyond about 84 deg of incidence
    dropout_probability: 0.01
    mixed_pixel_probability: 1.0            # every depth edge gives a beam between the two surfaces
    mixed_pixel_min_jump_m: 0.1
    specular_return_cos_min: 0.985          # glass and mirrors return within about 10 deg of normal
    stamp_jitter_std_s: 0.002
    scan_loss_probability: 0.01
  imu:
    vibration_accel_std_mps2: 0.1           # rotor vibration at hover (3.5x the white noise), grows with thrust
    vibration_gyro_std_radps: 0.005
    bias_jump_rate_per_s: 0.002             # small bias steps (temperature, knocks), about one in 8 min;
    accel_bias_jump_std_mps2: 0.01          # larger ones are the imu_bias_jump fault (a 0.05 m/s^2 vertical
    gyro_bias_jump_std_radps: 0.0005        # step loses the onboard height: docs/results.md)
    accel_range_mps2: 39.24                 # +-4 g
    gyro_range_radps: 5.236                 # +-300 deg/s
  vehicle:
    gust_rate_per_s: 0.05
    gust_peak_accel_mps2: 0.3
    gust_duration_s: 1.5
  people:
    count: 2
