image: sample_tile.9b6f1073.pgm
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
  vineyard: sample_tile.9b6f1073_vineyard.png
  obstacles: sample_tile.9b6f1073_obstacles.png
  classes: sample_tile.9b6f1073_classes.png
  overlay: sample_tile.9b6f1073_overlay.png
  occupancy: sample_tile.9b6f1073_occupancy.png
  rows: sample_tile.9b6f1073_rows.png
  rows_geojson: sample_tile.9b6f1073_rows.geojson
  route_geojson: sample_tile.9b6f1073_route.geojson
