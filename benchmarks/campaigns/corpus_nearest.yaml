# Nearest-frontier exploration (Yamauchi 1997) over the same corpus, worlds and seeds as corpus.yaml
# (the paper's strategy), for issue 23's comparison of the two:
#   hoverfly campaign benchmarks/campaigns/corpus_nearest.yaml --out runs/corpus_nearest --jobs 2
#   .venv/bin/python benchmarks/corpus_explore.py runs/corpus runs/corpus_nearest --paired
name: corpus_nearest
description: nearest-frontier exploration (Yamauchi 1997) over 43 buildings (26 development, 5 real plans, 12 held apart), seeds 1-2, 1200 s
pipeline: explore
set:
  duration_s: 1200
  write_log: false
axes:
  worlds:  # the sets interleaved (2 development, 1 held apart, 1 real plan, ...): a campaign stopped early has some of each
    [office-1, lab-1, office-901, ../plans/real/intel.yaml, atrium-1, corridor-1,
     lab-901, ../plans/real/aces.yaml, office-2, lab-2, atrium-901, ../plans/real/fhw.yaml,
     atrium-2, corridor-2, corridor-901, ../plans/real/orebro.yaml, office-3, lab-3,
     office-902, ../plans/real/freiburg-101.yaml, atrium-3, corridor-3, lab-902, office-4,
     lab-4, atrium-902, atrium-4, corridor-4, corridor-902, office-5,
     lab-5, office-903, atrium-5, corridor-5, lab-903, office-6,
     lab-6, atrium-903, atrium-6, corridor-6, corridor-903, lab-904, lab-905]
  strategies: [nearest]
  seeds: 1..2
metrics:
  - explored_fraction
  - time_to_90pct_s
  - distance_to_90pct_m
  - duration_s
  - distance_m
  - collisions
  - reactive_stops
  - pos_error_mean_m
  - nees_fraction_in_bounds
  - realtime_factor
