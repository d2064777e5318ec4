# Laser odometry over sparse logs (hoverfly scanmatch --preset wide): GMapping's corrected
# logs keep about one scan a metre, so the search spans +-1.6 m and +-80 deg on coarser tables.
onboard:
  match:
    sigma_m: 0.05
    table_resolution_m: 0.02
    step_xy_m: 0.02
    step_theta_rad: 0.008726646259971648    # 0.5 deg
    window_xy_m: 1.6
    window_theta_rad: 1.3962634015954636    # 80 deg
    cov_effective_points: 20.0
    max_std_xy_m: 0.3
  odometry:
    keyframe_policy: local_map              # each scan against the last three matched ones (0.25 m / 10 deg apart),
    keyframes_kept: 3                       # centred on no motion
    prediction: zero
    reset_after_failures: 1                 # a failed scan restarts the chain at once
    retry_window_scale: 1.5                 # a low-score match is retried in a 1.5x window
    retry_last_motion: true                 # and a failed one around the last matched motion
