# The ideal simulator, by name: the flight preset's values and every part of the truer sensor and world
# model off (which the defaults are too; this preset pins them off, so `--preset ideal` stays today's
# model whatever the defaults become). Compare with `--preset realistic`.
base: flight
sim:
  laser:
    noise_std_slope_m_per_m: 0.0
    noise_incidence_gain: 0.0
    surface_bias_std_m: 0.0
    floor_bias_std_m: 0.0
    dropout_grazing_cos_max: 0.0
    dropout_probability: 0.0
    mixed_pixel_probability: 0.0
    specular_return_cos_min: 1.0
    stamp_jitter_std_s: 0.0
    scan_loss_probability: 0.0
  imu:
    vibration_accel_std_mps2: 0.0
    vibration_gyro_std_radps: 0.0
    bias_jump_rate_per_s: 0.0
    accel_range_mps2: .inf
    gyro_range_radps: .inf
  vehicle:
    gust_rate_per_s: 0.0
  people:
    count: 0
  materials: []
  faults: []
