"""CRS safety: maps are in metres of a projected CRS, never in degrees or Web Mercator "metres".

A tile in a geographic CRS (EPSG:4326: degrees) has no pixel size in metres,
and Web Mercator (EPSG:3857) stretches distances by 1 / cos(latitude), about
1.35 at 42 deg N, so a robot would plan 35 % too far; both are refused with a
message that says how to reproject (the UTM zone of the tile's centre), unless
``--reproject`` asks vinemap to warp the tile on the fly (GDAL, bilinear).
"""

from __future__ import annotations

import math

from ..errors import ImageReadError, UsageError

__all__ = ["parse_crs", "crs_problem", "utm_for", "check_crs"]


def parse_crs(text: str, option: str = "--crs") -> str:
    """A CRS given by the user (``EPSG:25830``, WKT, PROJ) as vinemap stores it; a one-line error if invalid."""
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    try:
        crs = CRS.from_user_input(text)
    except (CRSError, ValueError, TypeError):
        raise UsageError(f"{option} == {text!r}: not a CRS GDAL knows (e.g. EPSG:25830)") from None
    return crs.to_string()


def _lonlat_centre(crs: str, transform, width: int, height: int):
    from rasterio.warp import transform as warp

    a, _, c, _, e, f = transform
    x, y = c + a * width / 2, f + e * height / 2
    lon, lat = warp(crs, "EPSG:4326", [x], [y])
    return lon[0], lat[0]


def utm_for(crs: str, transform, width: int, height: int) -> str | None:
    """The WGS 84 / UTM zone (EPSG:326zz north, 327zz south) of a raster's centre, or None."""
    try:
        lon, lat = _lonlat_centre(crs, transform, width, height)
    except Exception:
        return None
    if not (math.isfinite(lon) and math.isfinite(lat) and -80 <= lat <= 84):
        return None
    zone = min(60, int((lon + 180) // 6) + 1)
    return f"EPSG:{32600 + zone if lat >= 0 else 32700 + zone}"


def crs_problem(crs: str) -> str | None:
    """Why a map cannot be in this CRS (degrees, feet, Mercator), or None when it is a metric projected CRS."""
    from rasterio.crs import CRS

    c = CRS.from_user_input(crs)
    if c.is_geographic:
        return "is geographic (degrees), not metres"
    if c.to_dict().get("proj") == "merc" or c.to_epsg() in (3857, 3395, 900913, 102100):
        return ("is a Mercator projection, whose 'metres' are stretched by 1/cos(latitude) (x1.35 at 42 deg N): "
                "distances and the robot radius would be wrong")
    units = (c.linear_units or "").lower()
    if units not in ("metre", "meter", "metres", "meters", "m"):
        return f"has units of {c.linear_units or 'unknown'}, not metres"
    return None


def check_crs(crs: str | None, where, *, transform=None, width: int = 0, height: int = 0) -> None:
    """Refuse a raster whose CRS is not metric and projected, saying how to reproject it."""
    if not crs:
        return
    problem = crs_problem(crs)
    if problem is None:
        return
    target = utm_for(crs, transform, width, height) if transform is not None else None
    zone = f" (the UTM zone of its centre, {target})" if target else ""
    target = target or "EPSG:25830"
    raise ImageReadError(f"{where}: its CRS {crs} {problem}; reproject it to a projected CRS in metres{zone}: "
                         f"gdalwarp -t_srs {target} -r bilinear IN.tif OUT.tif, or pass --reproject {target}")
