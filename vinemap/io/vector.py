"""GeoJSON of the row stage: parcels, vine rows and corridors in the raster's CRS.

The FeatureCollection names its CRS the way GDAL's GeoJSON driver writes a
non-WGS84 layer (``"crs": {"type": "name", "properties": {"name":
"urn:ogc:def:crs:EPSG::25830"}}``), so GDAL, QGIS and geopandas open it in the
right place.  Coordinates are ``[x, y]`` (easting, northing) of the CRS,
computed from the raster's affine transform for pixel centres.
"""

from __future__ import annotations

import json
import logging

import numpy as np

from ..errors import MapFormatError

__all__ = ["crs_urn", "rows_feature_collection", "encode_geojson", "read_corridors", "read_geojson"]

log = logging.getLogger("vinemap")


def crs_urn(crs: str | None) -> str | None:
    """``urn:ogc:def:crs:EPSG::N`` for a CRS with an EPSG code (from 'EPSG:N', WKT, PROJ), else None.

    >>> crs_urn("EPSG:25830")
    'urn:ogc:def:crs:EPSG::25830'
    >>> crs_urn(None) is None
    True
    """
    if not crs:
        return None
    text = str(crs).strip()
    if text.upper().startswith("EPSG:") and text[5:].isdigit():
        return f"urn:ogc:def:crs:EPSG::{int(text[5:])}"
    try:
        from rasterio.crs import CRS

        code = CRS.from_user_input(text).to_epsg()
    except Exception:  # an unparsable CRS string: no CRS member
        code = None
    return None if code is None else f"urn:ogc:def:crs:EPSG::{code}"


def _pixel_to_xy(transform):
    """(K, 2) (row, col) pixel positions (centres at integers) -> (K, 2) (x, y) in the CRS."""
    a, b, c, d, e, f = (float(v) for v in transform)

    def to_xy(rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc, float)
        col, row = rc[:, 1] + 0.5, rc[:, 0] + 0.5
        return np.column_stack([a * col + b * row + c, d * col + e * row + f])

    return to_xy


def rounded(xy, digits: int) -> list:
    return np.round(np.asarray(xy, float), digits).tolist()


def _mask_polygons(mask: np.ndarray, offset: tuple[int, int], transform, digits: int) -> list:
    """Polygons (outer ring + holes, closed) of a boolean mask, along the pixels' own edges.

    ``offset`` is the (row, col) of the mask's top-left pixel in the raster.
    """
    from affine import Affine
    from rasterio.features import shapes

    a, b, c, d, e, f = (float(v) for v in transform)
    r0, c0 = offset
    t = Affine(a, b, a * c0 + b * r0 + c, d, e, d * c0 + e * r0 + f)
    m = np.ascontiguousarray(mask, np.uint8)
    polys = []
    for geom, value in shapes(m, mask=m.astype(bool), connectivity=8, transform=t):
        if value != 1:
            continue
        polys.append([rounded(ring, digits) for ring in geom["coordinates"]])
    return polys


def _clean(v):
    return None if v is None else (round(float(v), 4) if isinstance(v, float) else v)


def rows_feature_collection(result, *, transform, crs: str | None, resolution: float, name: str = "rows",
                            digits: int = 3) -> dict:
    """The row stage's parcels, rows and corridors as a GeoJSON FeatureCollection (a dict).

    ``transform`` is the raster's affine transform (a, b, c, d, e, f):
    x = a*col + b*row + c, y = d*col + e*row + f for the upper-left corner of
    pixel (row, col), as in the map YAML's ``transform``; ``resolution`` is
    the pixel size in metres.
    """
    to_xy = _pixel_to_xy(transform)
    feats = []
    for p in result.parcels:
        polys = _mask_polygons(p.mask, p.bbox[:2], transform, digits)
        if not polys:
            continue
        geom = ({"type": "Polygon", "coordinates": polys[0]} if len(polys) == 1
                else {"type": "MultiPolygon", "coordinates": polys})
        props = {"kind": "parcel", "id": p.id, "pattern": p.pattern,
                 "azimuth_deg": _clean(p.azimuth_deg), "spacing_m": _clean(p.spacing_m)}
        if p.pattern == "grid":
            props["azimuth2_deg"] = _clean(p.azimuth2_deg)
            props["spacing2_m"] = _clean(p.spacing2_m)
        props.update({"row_width_m": _clean(p.row_width_m), "confidence": round(float(p.confidence), 3),
                      "measured_share": round(float(p.measured_share), 3),
                      "area_m2": round(p.area_px * resolution * resolution, 1)})
        feats.append({"type": "Feature", "properties": props, "geometry": geom})
    for ln in result.lines:
        xy = to_xy(ln.points)
        props = {"kind": ln.kind, "parcel": ln.parcel, "index": ln.index, "direction": ln.direction,
                 "length_m": round(ln.length_px() * resolution, 2)}
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": rounded(xy, digits)}})
    fc = {"type": "FeatureCollection", "name": name}
    urn = crs_urn(crs)
    if urn:
        fc["crs"] = {"type": "name", "properties": {"name": urn}}
    elif crs:
        log.warning("the raster's CRS has no EPSG code; %s_rows.geojson names no CRS", name)
    fc["features"] = feats
    return fc


def encode_geojson(fc: dict) -> bytes:
    """GeoJSON bytes: one feature per line (diff-friendly), UTF-8, strict JSON (no NaN)."""
    head = {k: v for k, v in fc.items() if k != "features"}
    lines = [json.dumps(f, allow_nan=False, separators=(",", ":")) for f in fc["features"]]
    text = json.dumps(head, allow_nan=False)[:-1] + ',\n"features": [\n' + ",\n".join(lines) + "\n]\n}\n"
    return text.encode("utf-8")


#: most corridors a rows file may hold (a 16384-cell map of vineyard at 0.25 m has tens of thousands)
MAX_CORRIDORS = 100_000


def read_geojson(path, *, what: str, max_bytes: int = 256 * 1024 * 1024):
    """``(Path, document)`` of a GeoJSON file that ``vinemap build`` writes (``what`` names it in errors:
    "rows GeoJSON", "route graph"), read whole after checking that it is a regular file under ``max_bytes``.

    Raises
    ------
    MapFormatError
        Not a regular file, missing, too large, unreadable or not valid JSON.
    """
    from pathlib import Path

    path = Path(path)
    try:
        if path.exists() and not path.is_file():
            raise MapFormatError(f"{path}: not a regular file (a folder, device, FIFO or socket), so not a {what} "
                                 f"file")
        if not path.is_file():
            raise MapFormatError(f"{path}: no such file (expected the {what} that build --rows writes)")
        if path.stat().st_size > max_bytes:
            raise MapFormatError(f"{path}: {path.stat().st_size} bytes, over the {max_bytes}-byte limit for a "
                                 f"{what} file")
        doc = json.loads(path.read_bytes())
    except (OSError, UnicodeDecodeError) as exc:
        raise MapFormatError(f"{path}: cannot read ({exc.__class__.__name__})") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise MapFormatError(f"{path}: not valid JSON ({getattr(exc, 'msg', exc)})") from None
    except MapFormatError:
        raise
    except ValueError:  # an integer of more than 4300 digits (Python's int-from-text limit)
        raise MapFormatError(f"{path}: not valid JSON (a number with too many digits)") from None
    return path, doc


def read_corridors(path, *, max_bytes: int = 256 * 1024 * 1024, max_corridors: int = MAX_CORRIDORS) -> list[dict]:
    """The ``kind == "corridor"`` LineStrings of a row GeoJSON: [{'parcel', 'index', 'xy': (K, 2)}].

    Raises
    ------
    MapFormatError
        The file is unreadable, not GeoJSON, holds more than ``max_corridors``
        corridors, or a corridor geometry is bad.
    """
    path, doc = read_geojson(path, what="rows GeoJSON", max_bytes=max_bytes)
    if not isinstance(doc, dict) or doc.get("type") != "FeatureCollection" or not isinstance(doc.get("features"), list):
        raise MapFormatError(f"{path}: not a GeoJSON FeatureCollection")
    out = []
    for i, f in enumerate(doc["features"]):
        props = f.get("properties") if isinstance(f, dict) else None
        if not isinstance(props, dict) or props.get("kind") != "corridor":
            continue
        if len(out) >= max_corridors:
            raise MapFormatError(f"{path}: more than {max_corridors} corridors, more than vinemap checks in one "
                                 f"run; split the file")
        geom = f.get("geometry")
        coords = geom.get("coordinates") if isinstance(geom, dict) and geom.get("type") == "LineString" else None
        try:
            xy = np.asarray(coords, float)
        except (TypeError, ValueError, OverflowError):  # OverflowError: a 400-digit integer coordinate
            xy = np.zeros((0,))
        if (xy.ndim != 2 or xy.shape[1] < 2 or len(xy) < 2 or not np.all(np.isfinite(xy[:, :2]))
                or np.abs(xy[:, :2]).max() > 1e9):
            raise MapFormatError(f"{path}: features[{i}]: a corridor needs a LineString of at least two finite "
                                 f"points (|x|, |y| <= 1e9 m)")
        out.append({"parcel": props.get("parcel"), "index": props.get("index"), "xy": xy[:, :2]})
    return out
