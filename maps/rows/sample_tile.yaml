image: sample_tile.be3338bb.pgm
mode: trinary
resolution: 0.25
origin: [419745.5, 4623815.75, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
source_image: ../../vinemap/data/sample_tile.png
crs: EPSG:25830
transform: [0.25, 0.0, 419745.5, 0.0, -0.25, 4624015.75]
files:
  vineyard: sample_tile.be3338bb_vineyard.png
  obstacles: sample_tile.be3338bb_obstacles.png
  classes: sample_tile.be3338bb_classes.png
  overlay: sample_tile.be3338bb_overlay.png
  occupancy: sample_tile.be3338bb_occupancy.png
  rows: sample_tile.be3338bb_rows.png
  rows_geojson: sample_tile.be3338bb_rows.geojson
