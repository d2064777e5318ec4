image: freiburg-101.png
resolution: 0.05
origin:
- -49.60000000000001
- -9.25
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start: [0.109, -0.034, 31.64]  # x m, y m, yaw deg: the log's first corrected pose (hoverfly; map_server skips it)
