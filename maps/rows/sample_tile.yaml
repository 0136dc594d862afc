image: sample_tile.fe27cc38.pgm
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
  vineyard: sample_tile.fe27cc38_vineyard.png
  obstacles: sample_tile.fe27cc38_obstacles.png
  classes: sample_tile.fe27cc38_classes.png
  overlay: sample_tile.fe27cc38_overlay.png
  occupancy: sample_tile.fe27cc38_occupancy.png
  rows: sample_tile.fe27cc38_rows.png
  rows_geojson: sample_tile.fe27cc38_rows.geojson
  route_geojson: sample_tile.fe27cc38_route.geojson
