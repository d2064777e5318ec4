# SLAM in flight (issue 19) with the truer simulator (issue 20): hallways explored on seeds 1-5 with the
# realistic preset, the pose graph's corrections applied, the best particle's applied, and none
# (slam.apply_corrections, slam.correction_source), 600 s.
# SLAM's own error, the estimate's with and without the corrections, the corrections applied and
# refused; and the realistic model's collisions and coverage (issue 20's hallways seeds 1-5).
#   hoverfly campaign benchmarks/campaigns/slam_flight.yaml --out runs/slam_flight --jobs 2
name: slam_flight
description: hallways exploration, realistic simulator, SLAM corrections from the graph, from the particle, and none, seeds 1-5, 600 s
pipeline: explore
preset: realistic
set:
  duration_s: 600
  write_log: false
axes:  # seeds before settings: a campaign stopped early has each seed's settings side by side
  worlds: [hallways]
  seeds: 1..5
  settings:
    corrections: {slam.apply_corrections: true}
    no-corrections: {slam.apply_corrections: false}
    particle-corrections: {slam.apply_corrections: true, slam.correction_source: particle}
metrics:
  - pos_error_mean_m
  - pos_error_max_m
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
  - time_to_95pct_s
  - collisions
  - nees_fraction_in_bounds
compare: [settings]
