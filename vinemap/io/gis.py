"""Outputs a GIS opens in the right place: world files, Cloud-Optimized GeoTIFFs, parcel polygons.

- World files (``.pgw`` beside a PNG, ``.wld`` beside the PGM: six lines
  ``a, d, b, e, x, y`` for the *centre* of the upper-left pixel, in the
  raster's CRS, not the map frame of ``--local-frame``), ESRI ``.prj`` files
  and GDAL ``.aux.xml`` files with the CRS (GDAL reads a PNG's CRS from the
  latter only).
- ``build --gis``: Cloud-Optimized GeoTIFFs (DEFLATE, 512 px tiles, overviews)
  of the vineyard and obstacle probabilities (uint8 percent, 255 no-data), the
  class map (class index with a colour table, 255 no-data) and the occupancy
  grid (0 free, 100 occupied, 255 unknown, with a colour table), and the
  vineyard (and tree) parcels as GeoJSON polygons along the pixels' edges
  (``class``, ``area_m2``, ``mean_probability``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["world_file", "prj_text", "aux_xml", "cog_bytes", "parcels_feature_collection"]


def world_file(transform, step: int = 1) -> bytes:
    """World-file text of a raster with GDAL ``transform`` (upper-left corner) seen every ``step`` pixels."""
    a, b, c, d, e, f = (float(v) for v in transform)
    a, b, d, e = a * step, b * step, d * step, e * step
    x, y = c + (a + b) / 2, f + (d + e) / 2
    return "".join(f"{v!r}\n" for v in (a, d, b, e, x, y)).encode()


def prj_text(crs: str) -> bytes:
    """ESRI-flavoured WKT of a CRS, as ``.prj`` files hold it."""
    from rasterio.crs import CRS

    return CRS.from_user_input(crs).to_wkt(version="WKT1_ESRI").encode()


def aux_xml(crs: str) -> bytes:
    """A GDAL ``.aux.xml`` (PAM) file naming the CRS: GDAL, and so QGIS, reads a PNG's or PGM's CRS from it
    (GDAL reads their world files but not their ``.prj``)."""
    from xml.sax.saxutils import escape

    from rasterio.crs import CRS

    wkt = escape(CRS.from_user_input(crs).to_wkt(), {'"': "&quot;"})
    return f'<PAMDataset>\n  <SRS dataAxisToSRSAxisMapping="1,2">{wkt}</SRS>\n</PAMDataset>\n'.encode()


def cog_bytes(array: np.ndarray, transform, crs: str | None, *, nodata: int | None = 255, colormap=None,
              description: str = "", tags: dict | None = None) -> bytes:
    """A one-band uint8 Cloud-Optimized GeoTIFF in memory (deterministic bytes for the same input)."""
    from affine import Affine
    from rasterio.io import MemoryFile
    from rasterio.shutil import copy as rio_copy

    arr = np.ascontiguousarray(array, np.uint8)
    with MemoryFile() as src:
        with src.open(driver="GTiff", width=arr.shape[1], height=arr.shape[0], count=1, dtype="uint8", crs=crs,
                      transform=Affine(*[float(v) for v in transform]), nodata=nodata) as ds:
            ds.write(arr, 1)
            if colormap:
                ds.write_colormap(1, colormap)
            if description:
                ds.set_band_description(1, description)
            if tags:
                ds.update_tags(**tags)
        with MemoryFile() as dst:
            rio_copy(src.name, dst.name, driver="COG", COMPRESS="DEFLATE", BLOCKSIZE="512")
            return bytes(dst.read())


def parcels_feature_collection(labels: np.ndarray, probability: np.ndarray, classes, *, transform, crs,
                               resolution: float, min_area: float = 25.0, name: str = "parcels",
                               kinds=("vineyard", "trees"), digits: int = 3) -> dict:
    """Polygons of the 8-connected regions of each class in ``kinds`` (at least ``min_area`` m^2).

    ``labels`` is the class map (class indices, 255 unclassified) and
    ``probability`` the vineyard probability (NaN no-data); a polygon's
    ``mean_probability`` is the mean of the model's probability of its class
    over its pixels.  Polygons follow the pixels' edges, so rasterising them
    gives back the class map's regions exactly.
    """
    import cv2
    from affine import Affine
    from rasterio.features import shapes

    from .vector import rounded, crs_urn

    t = Affine(*[float(v) for v in transform])
    feats = []
    min_px = max(1, int(np.ceil(min_area / (resolution * resolution))))
    for kind in kinds:
        if kind not in classes:
            continue
        k = classes.index(kind)
        mask = (labels == k).astype(np.uint8)
        n, comp, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_px
        comp = np.where(keep[comp], comp, 0).astype(np.int32)
        p = np.nan_to_num(probability if kind == "vineyard" else np.full(labels.shape, np.nan, np.float32),
                          nan=0.0)
        sums = np.bincount(comp.ravel(), weights=p.ravel(), minlength=n)
        counts = stats[:, cv2.CC_STAT_AREA]
        polys: dict[int, list] = {}
        for geom, value in shapes(comp, mask=comp > 0, connectivity=8, transform=t):
            polys.setdefault(int(value), []).append([rounded(ring, digits) for ring in geom["coordinates"]])
        for i in sorted(polys):
            rings = polys[i]
            geom = ({"type": "Polygon", "coordinates": rings[0]} if len(rings) == 1
                    else {"type": "MultiPolygon", "coordinates": rings})
            props = {"kind": "parcel", "class": kind, "id": len(feats) + 1,
                     "area_m2": round(float(counts[i]) * resolution * resolution, 2)}
            if kind == "vineyard":
                props["mean_probability"] = round(float(sums[i] / counts[i]), 4)
            feats.append({"type": "Feature", "properties": props, "geometry": geom})
    fc = {"type": "FeatureCollection", "name": name}
    urn = crs_urn(crs)
    if urn:
        fc["crs"] = {"type": "name", "properties": {"name": urn}}
    fc["features"] = feats
    return fc
