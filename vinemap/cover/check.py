"""Checking a coverage route against a map (``vinemap check --route`` on a file ``vinemap cover`` wrote)."""

from __future__ import annotations

import numpy as np

from ..errors import NoPathError
from ..planning.search import free_space, validate_path
from .model import LEG_KINDS, off_line

__all__ = ["check_coverage_route", "is_coverage_route"]


def is_coverage_route(doc) -> bool:
    """Whether a GeoJSON document is a coverage route (``vinemap.kind == "coverage"``) rather than a route graph."""
    return isinstance(doc, dict) and isinstance(doc.get("vinemap"), dict) and doc["vinemap"].get("kind") == "coverage"


def check_coverage_route(grid, doc: dict, *, resolution: float, origin, robot_radius: float = 0.35,
                         corridors: list | None = None, tolerance: float = 0.3, chain_tolerance: float = 0.01,
                         unknown: str = "obstacle", free=None) -> dict:
    """Check a coverage route (a GeoJSON document as :func:`coverage_feature_collection` writes it) on a map.

    * every leg is a LineString of finite coordinates with a ``kind`` of :data:`LEG_KINDS`, free for a disc
      robot of ``robot_radius`` (:func:`vinemap.plan.validate_path` on the inflated map);
    * the legs are chained: each starts within ``chain_tolerance`` metres of where the one before ends;
    * with ``corridors`` (map frame), every corridor leg lies within ``tolerance`` metres of the mid-line of the
      corridor it names (``parcel``, ``corridor``), and that mid-line within ``tolerance`` of the leg.

    Coordinates are read in the document's frame and shifted by its ``vinemap.frame_origin``.  ``free`` is the
    inflated map when the caller has it already (:func:`vinemap.planning.check.check_navigability` passes
    it).  Returns a dict:
    ``legs``, ``blocked_legs``, ``broken_chain`` and ``off_corridor`` (leg indices), ``failures`` (one line
    each; empty when the route holds).
    """
    failures: list = []
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        return {"legs": 0, "blocked_legs": [], "broken_chain": [], "off_corridor": [],
                "failures": ["not a GeoJSON FeatureCollection (no features array)"]}
    meta = doc.get("vinemap") if isinstance(doc.get("vinemap"), dict) else {}
    try:
        off = np.asarray(meta.get("frame_origin", [0.0, 0.0]), float).reshape(2)
    except (TypeError, ValueError):
        off = np.zeros(2)
        failures.append("vinemap.frame_origin is not a pair of numbers")
    legs = []
    for k, f in enumerate(feats):
        g = f.get("geometry") if isinstance(f, dict) else None
        props = f.get("properties") if isinstance(f, dict) and isinstance(f.get("properties"), dict) else {}
        try:
            if not isinstance(g, dict) or g.get("type") != "LineString":
                raise ValueError
            xy = np.asarray(g["coordinates"], float)
            if xy.ndim != 2 or xy.shape[1] < 2 or len(xy) < 2 or not np.isfinite(xy[:, :2]).all():
                raise ValueError
        except (TypeError, ValueError, KeyError):
            failures.append(f"feature {k}: not a LineString of finite coordinates")
            continue
        if props.get("kind") not in LEG_KINDS:
            failures.append(f"feature {k}: kind {props.get('kind')!r} is not one of {', '.join(LEG_KINDS)}")
        legs.append((k, xy[:, :2] + off, props))
    if not legs:
        failures.append("the route has no legs")
    res = float(resolution)
    if free is None:
        free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    H = free.shape[0]
    ox, oy = float(origin[0]), float(origin[1])
    blocked, broken, off_corridor = [], [], []
    for k, xy, _ in legs:
        rc = np.stack([H - (xy[:, 1] - oy) / res - 0.5, (xy[:, 0] - ox) / res - 0.5], axis=1)
        try:
            validate_path(free, rc)
        except NoPathError:
            blocked.append(k)
    for (k0, a, _), (k1, b, _) in zip(legs[:-1], legs[1:]):
        if np.hypot(*(a[-1] - b[0])) > chain_tolerance:
            broken.append(k1)
    if blocked:
        failures.append(f"{len(blocked)} leg(s) not free for a {robot_radius:g} m robot, e.g. leg {blocked[0]}")
    if broken:
        failures.append(f"{len(broken)} leg(s) do not start where the leg before ends, e.g. leg {broken[0]}")
    if corridors is not None:
        by_key: dict = {}
        for c in corridors:
            by_key.setdefault((c.get("parcel"), c.get("index")), []).append(np.asarray(c["xy"], float))
        for k, xy, props in legs:
            if props.get("kind") != "corridor":
                continue
            mids = by_key.get((props.get("parcel"), props.get("corridor")), [])
            if not any(off_line(xy, mid) <= tolerance and off_line(mid, xy) <= tolerance for mid in mids):
                off_corridor.append(k)
        if off_corridor:
            failures.append(f"{len(off_corridor)} corridor leg(s) further than {tolerance:g} m from their corridor's "
                            f"mid-line (or naming no corridor of the row file), e.g. leg {off_corridor[0]}")
    return {"legs": len(legs), "blocked_legs": blocked, "broken_chain": broken, "off_corridor": off_corridor,
            "failures": failures}
