# A campaign in a minute: 2 worlds x 2 seeds of 5 s explorations, the paired comparison of the
# worlds and the summary (what tests/test_campaign.py runs, a little longer).
#   hoverfly campaign benchmarks/campaigns/smoke.yaml --out runs/smoke --jobs 2
#   ray start --head && hoverfly campaign benchmarks/campaigns/smoke.yaml --out runs/smoke-ray --ray auto
name: smoke
pipeline: explore
set:
  duration_s: 5
  write_log: false
axes:
  worlds: [room, lab]
  seeds: 1..2
metrics: [explored_fraction, distance_m, pos_error_mean_m, realtime_factor]
compare: [worlds]
