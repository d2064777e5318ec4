# Flight (fly, explore, simulate, demo): the onboard matcher's search is centred on the EKF's
# prediction, SLAM runs on scans every 0.4 m in a worker with one core. Why each value:
# docs/estimation.md (matcher and EKF) and docs/slam.md (the RBPF in flight).
onboard:
  match:
    window_xy_m: 0.05                       # the EKF predicts the 25 ms between scans to millimetres
    window_theta_rad: 0.03490658503988659   # 2 deg
    cov_half_steps: 3
    cov_effective_points: 1000.0            # the EKF models the correlated odometry error itself
    cov_max_extent_m: 1.0                   # past the window: along a corridor the window must not cap it (issue 23)
    max_std_xy_m: 1.0                       # and such a match still gives y and yaw
    thinning_smoothing_points: 2            # plain thinning of noisy points biases the yaw
    refine_iterations: 5
  odometry:
    keyframe_distance_m: 100.0              # keyframes for overlap only, not distance or angle
    keyframe_angle_rad: 6.283185307179586
    retry_window_scale: 6.0
    keyframe_min_inlier_fraction: 0.8
    keyframe_inlier_range_m: 10.0
    keyframe_max_std_xy_m: 0.05             # a map that no longer pins the scan down: take the scan (issue 23)
  ekf:
    initial_position_std_m: 0.0001          # the start pose defines the world frame of the flight
    initial_yaw_std_rad: 2.0e-05
    accel_unmodelled_vertical_density_mps2_per_sqrt_hz: 0.0005
    odom_keyframe_std_m: 0.0008             # odometry drift model, calibrated on room seeds 11-18
    odom_keyframe_std_rad: 0.0002
    odom_bias_std_m: 0.0009
    odom_bias_std_rad: 0.000225
    odom_bias_length_m: 2.0
    odom_bias_yaw_length_m: 0.85
    pose_covariance_scale: 0.2
    odom_keyframe_match_excess: 1.0         # a keyframe placed along a corridor drifts along it (issue 23)
    odom_bias_match_excess: 25.0            # and so does the odometry matched along one (issue 23)
    match_excess_cap_m: 0.03                # as calibrated, when the window capped the matches at about 3 cm
    gate_recover: state                     # a gated run widens the filter, not the matches (issue 20)
slam:
  rbpf:
    particles: 10
    linear_update_m: 0.4
    angular_update_rad: 0.3
    motion_floor_xy_m: 0.003
    motion_floor_theta_rad: 0.0017453292519943296
    window_xy_min_m: 0.06
    window_theta_min_rad: 0.03490658503988659
    loop_gap_scans: 50
    query_range_margin_m: 2.0
    threads: 1                              # the worker has one core, the flight loop the other
    proposal_sample_scale: 0.25             # the proposal's std is 3.6x the matches' error in flight (docs/slam.md)
    proposal:
      range_max_m: 12.0
  pose_graph:
    min_score_per_point: 0.7                # the in-flight loop matches that slid (> 5 cm) scored 0.53-0.70 (docs/slam.md)
  online_graph:                             # the chain as the odometry's measured step error (5.6-8.2 mm rms a 0.4 m step)
    step_std_xy_m: 0.003
    step_std_per_m: 0.01
    step_std_theta_rad: 0.0008726646259971648   # 0.05 deg
    step_std_per_rad: 0.01
  grid:
    l_occ: 1.0                              # one pass marks a cell free, one return occupied
    l_free: -1.2
exploration:
  forgive_blacklist: true                   # lift blacklisted goals once before ending (issue 23)
  squeeze_radius_m: 0.25                    # nothing reachable: try a cost map lethal within 0.25 m only
  frontier:
    goal_min_clearance_m: 0.35              # a frontier in clutter may take a goal in the margin band
  costmap:
    vehicle_radius_m: 0.3                   # the vehicle's 0.28 m plus 0.1 m keeps a 0.9 m door open
    margin_m: 0.1
