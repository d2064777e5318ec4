image: aces.png
resolution: 0.05
origin:
- -26.3
- -47.400000000000006
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start: [0.897, -0.181, -26.01]  # x m, y m, yaw deg: the log's first corrected pose (hoverfly; map_server skips it)
