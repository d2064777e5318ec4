# SLAM over a recorded log (hoverfly replay): every scan processed (GMapping's corrected logs
# keep about one scan a metre), local matches against the particle's old scans too, a wide
# particle window and a weak laser-odometry prior. Chosen on Intel and ACES seeds 0-29
# (docs/results.md, docs/experiments.md).
slam:
  rbpf:
    linear_update_m: 0.0
    angular_update_rad: 0.0
    window_xy_max_m: 1.2
    local_map_old_scans: true
    motion_prior_std_xy_m: 2.0
