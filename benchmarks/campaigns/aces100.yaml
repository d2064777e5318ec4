# ACES, laser-only SLAM with the replay default over seeds 0-99: the study of docs/results.md
# ("ACES laser-only over 100 seeds"), which benchmarks/slam_real.py ran as
#   slam_real.py --logs aces --modes laser --seeds $(seq -s, 0 99) --seeds-for aces
# About 25-50 s a seed on this project's 2 shared cores (1-1.5 h at --jobs 1).
#   hoverfly campaign benchmarks/campaigns/aces100.yaml --out runs/aces100 --jobs 2
# The log is one of /work/shared/data/real (see its README); ACES has no relations file, so
# the figure to compare with published ones is near_trans_error_mean_m (pairs of scans whose
# corrected positions are <= 1 m apart, how Kümmerle's relations are made).
name: aces100
description: ACES laser-only, replay default (RBPF 30 particles + pose graph), seeds 0-99
pipeline: replay
preset: replay
set:
  slam.rbpf.particles: 30
  replay.odometry: false
  replay.pose_graph: true
axes:
  logs:
    aces: /work/shared/data/real/carmen_corrected/aces-corrected.log.gz
  seeds: 0..99
metrics:
  - near_trans_error_mean_m
  - near_rot_error_mean_deg
  - trans_error_mean_m
  - ate_m
  - realtime_factor
  - wall_s
  - peak_memory_mb
