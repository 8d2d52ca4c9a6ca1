free_thresh: 0.196
image: Vis_map.pgm
negate: 0
occupied_thresh: 0.65
origin:
- 0.0
- 0.0
- 0.0
resolution: 0.05
