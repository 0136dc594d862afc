image: sample_tile.0cbc4f8b.pgm
mode: trinary
resolution: 0.25
origin: [419745.5, 4623815.75, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
source_image: ../vinemap/data/sample_tile.png
crs: EPSG:25830
transform: [0.25, 0.0, 419745.5, 0.0, -0.25, 4624015.75]
files:
  vineyard: sample_tile.0cbc4f8b_vineyard.png
  obstacles: sample_tile.0cbc4f8b_obstacles.png
  classes: sample_tile.0cbc4f8b_classes.png
  overlay: sample_tile.0cbc4f8b_overlay.png
  occupancy: sample_tile.0cbc4f8b_occupancy.png
