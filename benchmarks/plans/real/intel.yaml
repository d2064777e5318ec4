image: intel.png
resolution: 0.05
origin:
- -10.65
- -23.35
- 0.0
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
mode: trinary
start: [0.600, -0.032, -20.32]  # x m, y m, yaw deg: the log's first corrected pose (hoverfly; map_server skips it)
