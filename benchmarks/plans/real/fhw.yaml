image: fhw.png
resolution: 0.05
origin:
- -4.8
- -30.2
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start: [1.005, 0.140, 7.40]  # x m, y m, yaw deg: the log's first corrected pose (hoverfly; map_server skips it)
