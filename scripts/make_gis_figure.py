"""docs/gis_sample.png: what vinemap build --gis --rows writes, drawn as QGIS would, over the orthophoto.

    python scripts/make_gis_figure.py

Each layer is read back from the files the build wrote, through GDAL
(rasterio, pyogrio), and placed by its own CRS coordinates on the
orthophoto's grid (the shipped sample tile, placed by its world file): the
occupancy COG (occupied tinted), the vineyard parcel polygons (yellow
outlines) and the row stage's row centrelines (red) and corridors (cyan).
A layer in the wrong place would show as an offset from the vines.
PNOA 2020 (c) IGN Espana / ITACyL.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TILE = ROOT / "vinemap" / "data" / "sample_tile.png"


def main() -> int:
    import rasterio

    from vinemap.io.mapfile import map_files

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run(["vinemap", "build", str(TILE), "-o", str(tmp), "--gis", "--rows", "-q"], check=True,
                       stdout=subprocess.DEVNULL)
        files = map_files(tmp / "sample_tile.yaml")
        with rasterio.open(TILE) as ds:  # the orthophoto, placed by its world file
            photo = np.moveaxis(ds.read([1, 2, 3]), 0, -1).copy()
            inv = ~ds.transform
        with rasterio.open(files["occupancy_tif"]) as ds:
            occ, t_occ = ds.read(1), ds.transform
        # the occupancy layer onto the photo's pixels through CRS coordinates
        rows, cols = np.mgrid[0:photo.shape[0], 0:photo.shape[1]]
        with rasterio.open(TILE) as ds:
            xs, ys = rasterio.transform.xy(ds.transform, rows.ravel(), cols.ravel())
        rr, cc = rasterio.transform.rowcol(t_occ, xs, ys)
        rr, cc = np.clip(np.asarray(rr), 0, occ.shape[0] - 1), np.clip(np.asarray(cc), 0, occ.shape[1] - 1)
        occupied = (occ[rr, cc] == 100).reshape(photo.shape[:2])
        out = photo.astype(np.float32)
        out[occupied] = 0.6 * out[occupied] + 0.4 * np.array([255, 60, 160], np.float32)
        out = np.rint(out).astype(np.uint8)[:, :, ::-1].copy()

        def px(coords):
            xy = np.asarray(coords, float)
            c, r = inv * (xy[:, 0], xy[:, 1])
            return np.round(np.column_stack([c, r])).astype(np.int32)

        parcels = json.loads(files["parcels_geojson"].read_text())
        for f in parcels["features"]:
            g = f["geometry"]
            if f["properties"].get("layer", "parcels") != "parcels":  # with --rows the file holds the rows too
                continue
            polys = [g["coordinates"]] if g["type"] == "Polygon" else g["coordinates"]
            for poly in polys:
                for ring in poly:
                    cv2.polylines(out, [px(ring)], True, (0, 230, 255), 2, cv2.LINE_AA)
        rows_fc = json.loads(files["rows_geojson"].read_text())
        for f in rows_fc["features"]:
            kind = f["properties"]["kind"]
            if kind in ("row", "corridor"):
                colour = (40, 40, 255) if kind == "row" else (255, 230, 0)
                cv2.polylines(out, [px(f["geometry"]["coordinates"])], False, colour, 1, cv2.LINE_AA)
    path = ROOT / "docs" / "gis_sample.png"
    cv2.imwrite(str(path), out)
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
