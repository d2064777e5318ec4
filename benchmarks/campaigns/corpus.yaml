# Exploration over the building corpus (issue 23): the 26 development buildings (generated, kinds x
# seeds 1-6, lab-901 and lab-903: where the mechanisms were chosen), the five floor plans of real logs
# (benchmarks/plans/real, made by benchmarks/real_floorplans.py) and the 12 held-apart buildings (kinds x
# seeds 901-903 but lab-901 and lab-903, which diagnoses looked at, and lab-904 and lab-905 in their
# place: never used for a choice), 2 seeds each, 20 minutes of flight at most, the paper's strategy.
#   hoverfly campaign benchmarks/campaigns/corpus.yaml --out runs/corpus --jobs 2
#   .venv/bin/python benchmarks/corpus_explore.py runs/corpus       # the tables, held-apart apart
# About 1 min 20 s of one core a flight (6-8x real time): about 2 h of CPU in all.
name: corpus
description: paper's exploration strategy over 43 buildings (26 development, 5 real plans, 12 held apart), seeds 1-2, 1200 s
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
