image: orebro.png
resolution: 0.05
origin:
- -35.650000000000006
- -17.8
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start: [0.256, 0.016, 35.46]  # x m, y m, yaw deg: the log's first corrected pose (hoverfly; map_server skips it)
