# The paper's exploration strategy (frontier goals by I_UR + I_SU) against nearest-frontier
# exploration (Yamauchi 1997) in the same worlds and seeds, 600 s budget: what
#   benchmarks/explore.py --compare --worlds hallways --seeds 1 2 3 4 5 --jobs 2
# ran (docs/results.md, "Strategies in hallways"); explore.py --compare now runs this spec.
# About 2 min a flight at --jobs 2 on this project's 2 shared cores.
#   hoverfly campaign benchmarks/campaigns/explore_compare.yaml --out runs/explore_compare --jobs 2
# No flight.log (about 200 MB a flight): the flights and their metrics are the same without it;
# only realtime_factor and wall_s are about 10 % better than with the log written.
name: explore_compare
description: paper vs nearest-frontier exploration, hallways, seeds 1-5, 600 s budget
pipeline: explore
set:
  duration_s: 600
  write_log: false
axes:
  worlds: [hallways]
  strategies: [paper, nearest]
  seeds: 1..5
metrics:
  - time_to_95pct_s
  - distance_to_95pct_m
  - time_to_90pct_s
  - explored_fraction
  - collisions
  - pos_error_mean_m
  - pos_error_max_m
  - realtime_factor
compare: [strategies]
