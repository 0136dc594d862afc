image: sample_tile.2b63939f.pgm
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
  vineyard: sample_tile.2b63939f_vineyard.png
  obstacles: sample_tile.2b63939f_obstacles.png
  classes: sample_tile.2b63939f_classes.png
  overlay: sample_tile.2b63939f_overlay.png
  occupancy: sample_tile.2b63939f_occupancy.png
