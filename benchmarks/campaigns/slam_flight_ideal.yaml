# SLAM in flight (issue 19) with the default (ideal) simulator: hallways explored on seeds 1-5, the pose
# graph's corrections applied and not (slam.apply_corrections), 600 s: SLAM's own error (the graph's and
# the best particle's), the estimate's with and without the corrections, the corrections applied and
# refused.  The realistic simulator's flights are slam_flight.yaml.
#   hoverfly campaign benchmarks/campaigns/slam_flight_ideal.yaml --out runs/slam_flight_ideal --jobs 2
name: slam_flight_ideal
description: hallways exploration, ideal simulator, SLAM corrections from the graph and none, seeds 1-5, 600 s
pipeline: explore
set:
  duration_s: 600
  write_log: false
axes:
  worlds: [hallways]
  seeds: 1..5
  settings:
    corrections: {slam.apply_corrections: true}
    no-corrections: {slam.apply_corrections: false}
metrics:
  - pos_error_mean_m
  - pos_error_max_m
  - horizontal_pos_error_mean_m
  - slam_pos_error_mean_m
  - slam_pos_error_final_m
  - slam_particle_pos_error_mean_m
  - slam_particle_pos_error_final_m
  - odometry_pos_error_mean_m
  - odometry_pos_error_final_m
  - slam_corrections_applied
  - slam_corrections_refused
  - slam_loops_closed
  - explored_fraction
  - collisions
compare: [settings]
