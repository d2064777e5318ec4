# The first 8 seeds of aces100.yaml: the scaling measurement of docs/results.md ("Campaigns"),
#   hoverfly campaign benchmarks/campaigns/aces8.yaml --out runs/aces8-j1 --jobs 1
#   hoverfly campaign benchmarks/campaigns/aces8.yaml --out runs/aces8-j2 --jobs 2
name: aces8
description: ACES laser-only, replay default, seeds 0-7 (the scaling measurement of docs/results.md)
pipeline: replay
preset: replay
set:
  slam.rbpf.particles: 30
  replay.odometry: false
  replay.pose_graph: true
axes:
  logs:
    aces: /work/shared/data/real/carmen_corrected/aces-corrected.log.gz
  seeds: 0..7
metrics:
  - near_trans_error_mean_m
  - near_rot_error_mean_deg
  - trans_error_mean_m
  - ate_m
  - realtime_factor
  - wall_s
  - peak_memory_mb
