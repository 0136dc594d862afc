image: sample_tile.de62defc.pgm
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
  vineyard: sample_tile.de62defc_vineyard.png
  obstacles: sample_tile.de62defc_obstacles.png
  classes: sample_tile.de62defc_classes.png
  overlay: sample_tile.de62defc_overlay.png
  occupancy: sample_tile.de62defc_occupancy.png
  rows: sample_tile.de62defc_rows.png
  rows_geojson: sample_tile.de62defc_rows.geojson
  route_geojson: sample_tile.de62defc_route.geojson
