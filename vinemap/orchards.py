"""Orchards: regular lattices of tree crowns on bare soil, occupied as whole parcels.

The fusion stage learns obstacles from the labelled tiles, and only one of
them has orchards, so held out, an orchard of young almond or olive trees
(dots of 1.5-3 m on bright soil, 5-9 m apart) comes out free: each crown is
too small and the soil between them looks like a field.  An orchard is
still no place to drive across, and the labels draw it as one parcel of
trees.  This rule finds orchards by their geometry instead of their
texture:

1. **Crowns.**  On the image averaged 2 x 2, pixels darker than their
   ``background_m`` mean by ``contrast`` (luminance, 0-1) are grouped into
   8-connected blobs; blobs of ``min_area``-``max_area`` m² no longer than
   ``max_side`` m are crown candidates, each at its centroid.
2. **Lattice.**  A crown is on a lattice when its nearest neighbour is
   ``spacing[0]``-``spacing[1]`` m away and its fourth nearest within
   ``regularity`` times that (a square or rectangular grid: four neighbours
   at one or two distances), and at least three of its four nearest are on
   the lattice too (checked three times, so ragged edges fall away).
   Goblet vines (2-3.5 m grids) and vine rows (continuous bands) fail the
   spacing; scattered trees fail the regularity.
3. **Orchards.**  Lattice crowns linked to a neighbour within ``link``
   times their spacing form groups; a group of at least ``min_trees`` is
   an orchard.  Its cells are the disks of one spacing (``cover``) around
   its crowns, closed with a disk of ``close`` spacings (gaps of missing
   trees), each orchard on its own so that a road between two orchards is
   not bridged.

Measured by leave-one-tile-out on the four training tiles (``scripts/map_eval.py``),
added alone to the stage with no rules: trees occupied 0.607 -> 0.865 pooled
(the held-out orchard tile 0.10 -> 0.86), every other share unchanged to 0.001.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np

from .errors import finite, rule_from_mapping

__all__ = ["OrchardRule", "orchard_mask", "crown_candidates"]


_UPPER = {"regularity": 5.0, "link": 5.0, "cover": 3.0, "close": 4.0, "contrast": 1.0, "background_m": 100.0,
          "min_area": 1000.0, "max_area": 1000.0, "max_side": 50.0}


@dataclass(frozen=True)
class OrchardRule:
    """Parameters of :func:`orchard_mask` (lengths in metres, areas in m²)."""

    spacing: tuple[float, float] = (4.4, 10.0)
    regularity: float = 1.8
    min_trees: int = 60
    link: float = 1.6
    cover: float = 1.0
    close: float = 2.0
    contrast: float = 0.06
    background_m: float = 10.0
    min_area: float = 0.75
    max_area: float = 30.0
    max_side: float = 8.0

    def __post_init__(self):
        lo, hi = (tuple(self.spacing) + (None, None))[:2] if isinstance(self.spacing, (tuple, list)) else (None, None)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and finite(v) for v in (lo, hi)) \
                or not 0 < lo < hi or len(self.spacing) != 2:
            raise ValueError(f"orchard spacing == {self.spacing!r}, must be two numbers 0 < low < high (m)")
        object.__setattr__(self, "spacing", (float(lo), float(hi)))
        if isinstance(self.min_trees, bool) or not isinstance(self.min_trees, int) or self.min_trees < 5:
            raise ValueError(f"orchard min_trees == {self.min_trees!r}, must be an integer >= 5")
        for f in fields(self):
            if f.name in ("spacing", "min_trees"):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not finite(v) or v <= 0:
                raise ValueError(f"orchard {f.name} == {v!r}, must be a finite number > 0")
        if self.regularity < 1 or self.min_area >= self.max_area:
            raise ValueError("orchard regularity must be >= 1 and min_area < max_area")
        # bounds that keep the work small (a file is data: no parameter may make a build hang)
        if self.spacing[1] > 30:
            raise ValueError(f"orchard spacing == {self.spacing!r}, its high end must be at most 30 (m)")
        if self.min_trees > 1_000_000:
            raise ValueError(f"orchard min_trees == {self.min_trees!r}, must be at most 1000000")
        for name, hi in _UPPER.items():
            v = getattr(self, name)
            if v > hi:
                raise ValueError(f"orchard {name} == {v!r}, must be at most {hi:g}")

    def to_dict(self) -> dict:
        d = asdict(self)
        d["spacing"] = list(self.spacing)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "OrchardRule":
        return rule_from_mapping(cls, d, "orchard")  # a JSON list for spacing becomes a tuple in __post_init__


def crown_candidates(image: np.ndarray, rule: OrchardRule, resolution: float = 0.25,
                     valid: np.ndarray | None = None) -> np.ndarray:
    """(n, 2) float64 crown centres (x = column, y = row, full-resolution pixels), in blob order.

    With ``valid``, no-data pixels take no part (means over valid pixels; a crown lies in valid cells).
    """
    img = np.asarray(image)
    H, W = img.shape[:2]
    f = 2
    h, w = -(-H // f), -(-W // f)
    if (h * f, w * f) != (H, W):
        img = cv2.copyMakeBorder(img, 0, h * f - H, 0, w * f - W, cv2.BORDER_REPLICATE)
    from .tracks import cell_luminance

    rs = resolution * f
    L, bg, v = cell_luminance(img, valid, f, (h, w), int(round(rule.background_m / rs)) | 1)
    dark = L < bg - np.float32(rule.contrast)
    if v is not None:
        dark &= v >= np.float32(1.0)  # a crown lies in whole valid cells
    dark = dark.astype(np.uint8)
    del L, bg, v
    n, _, st, cen = cv2.connectedComponentsWithStats(dark, connectivity=8)
    area = st[1:, cv2.CC_STAT_AREA] * rs * rs
    side = np.maximum(st[1:, cv2.CC_STAT_WIDTH], st[1:, cv2.CC_STAT_HEIGHT]) * rs
    ok = (area >= rule.min_area) & (area <= rule.max_area) & (side <= rule.max_side)
    return cen[1:][ok] * f + (f - 1) / 2


def _lattice(xy: np.ndarray, rule: OrchardRule, resolution: float):
    from scipy.spatial import cKDTree

    d, i = cKDTree(xy).query(xy, k=5)
    d = d[:, 1:] * resolution
    d1 = d[:, 0]
    ok = (d1 >= rule.spacing[0]) & (d1 <= rule.spacing[1]) & (d[:, 3] <= rule.regularity * d1)
    for _ in range(3):
        ok &= ok[i[:, 1:]].sum(1) >= 3
    return ok, d1


def _groups(xy: np.ndarray, ok: np.ndarray, d1: np.ndarray, rule: OrchardRule, resolution: float) -> np.ndarray:
    """Orchard index per crown (-1: none)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    out = np.full(len(xy), -1)
    idx = np.flatnonzero(ok)
    if len(idx) < rule.min_trees:
        return out
    p, s = xy[idx], d1[idx]
    pairs = cKDTree(p).query_pairs(r=rule.link * s.max() / resolution, output_type="ndarray")
    if len(pairs):
        dist = np.hypot(*(p[pairs[:, 0]] - p[pairs[:, 1]]).T) * resolution
        pairs = pairs[dist <= rule.link * np.minimum(s[pairs[:, 0]], s[pairs[:, 1]])]
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(p), len(p)))
    _, lab = connected_components(g, directed=False)
    size = np.bincount(lab)
    big = size[lab] >= rule.min_trees
    _, dense = np.unique(lab[big], return_inverse=True)
    out[idx[big]] = dense
    return out


def orchard_mask(image: np.ndarray, rule: OrchardRule | None = None, *, resolution: float = 0.25,
                 valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the cells of the orchards in ``image`` (RGB) by ``rule`` (see the module's text);
    ``valid`` (H, W bool) keeps no-data pixels out of the crowns."""
    rule = rule or OrchardRule()
    H, W = np.asarray(image).shape[:2]
    out = np.zeros((H, W), bool)
    xy = crown_candidates(image, rule, resolution, valid)
    if len(xy) < max(5, rule.min_trees):
        return out
    ok, d1 = _lattice(xy, rule, resolution)
    group = _groups(xy, ok, d1, rule, resolution)
    cell = 2  # orchard cells are painted on a 0.5 m grid (at 0.25 m/px)
    rc = resolution * cell
    for g in range(int(group.max()) + 1):
        k = group == g
        p = xy[k] / cell - (cell - 1) / (2 * cell)  # centres on the coarse grid
        s = float(np.median(d1[k]))
        r = max(1, int(round(rule.cover * s / rc)))
        c = max(1, int(round(rule.close * s / rc)))
        pad = r + c + 2
        x0, y0 = max(int(p[:, 0].min()) - pad, 0), max(int(p[:, 1].min()) - pad, 0)
        x1 = min(int(math.ceil(p[:, 0].max())) + pad + 1, -(-W // cell))
        y1 = min(int(math.ceil(p[:, 1].max())) + pad + 1, -(-H // cell))
        m = np.zeros((y1 - y0, x1 - x0), np.uint8)
        for x, y in np.rint(p - (x0, y0)).astype(int):
            cv2.circle(m, (int(x), int(y)), r, 1, -1)
        disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * c + 1, 2 * c + 1))
        m = cv2.morphologyEx(m, cv2.MORPH_CLOSE, disk)  # the default border: no erosion from the edge
        up = np.repeat(np.repeat(m.astype(bool), cell, 0), cell, 1)
        Y0, X0 = y0 * cell, x0 * cell
        Y1, X1 = min(Y0 + up.shape[0], H), min(X0 + up.shape[1], W)
        out[Y0:Y1, X0:X1] |= up[:Y1 - Y0, :X1 - X0]
    return out
