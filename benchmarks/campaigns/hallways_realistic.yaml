# hallways explored with the truer simulator (issue 20): the realistic preset's sensor and world
# model (range- and incidence-dependent noise, mixed pixels, glass, people, IMU vibration and bias
# jumps, gusts), seeds 1-5, 600 s, the paper's strategy.  The ideal model's flights are those of
# explore_compare.yaml (the flight preset is the ideal model; presets: [ideal, realistic] flies both).
#   hoverfly campaign benchmarks/campaigns/hallways_realistic.yaml --out runs/hallways_realistic --jobs 2
name: hallways_realistic
description: hallways exploration with the realistic simulator, seeds 1-5, 600 s
pipeline: explore
set:
  duration_s: 600
  write_log: false
axes:
  worlds: [hallways]
  presets: [realistic]
  seeds: 1..5
metrics:
  - explored_fraction
  - time_to_95pct_s
  - collisions
  - reactive_stops
  - pos_error_mean_m
  - pos_error_max_m
  - nees_fraction_in_bounds
  - scan_matches_failed
