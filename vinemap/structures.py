"""Structures: buildings, roofs, pools and parked machinery, occupied whatever the bright-ground rule says.

The fusion stage's bright-ground rule (:class:`vinemap.traversability.GroundRule`)
frees bright pixels without vineyard evidence, and a roof is bright: held
out, 0.06-0.22 of the structure cells of the two tiles that have them were
occupied, though the tree ensemble alone had called 0.69-0.95 of them
obstacles.  Farm buildings in this land share a look that bare ground does
not have: a colour soil has not (red roof tiles, neutral grey or white
sheet metal and concrete, blue-green water) inside a sharp edge (a roof's
outline, a pool's rim), where a chalky patch of soil or a tree's shadow fades
out.  This rule finds them by that look:

1. **Colour.**  On the image averaged 2 x 2 (as the model normalises it,
   :mod:`vinemap.photometric`), a pixel is a candidate when it is
   *neutral* (chroma below ``neutral_chroma`` and below ``neutral_contrast``
   times the mean chroma of the bright pixels, luminance above
   ``neutral_luminance``, within a ``background_m`` square: where the soil
   itself is chalk-white, grey is its colour, not a roof's), *red* (red the largest band, hue within
   ``red_hue`` degrees of red, chroma above ``red_chroma``) or *water*
   (blue above both red and green by ``water_margin``, luminance above
   ``water_luminance``: tree shadows are bluish too, but dark).
2. **Blobs.**  Candidates opened with a 3 x 3 cross (one averaged pixel,
   0.5 m at 0.25 m/px) form 8-connected blobs; a blob of
   ``min_area``-``max_area`` m² no longer than ``max_side`` m is kept when
   the mean gradient on its edge (a two-pixel band across its outline; the
   RMS over the bands, so that a grey roof on soil of its own brightness has
   one) is at least ``edge`` per metre.
3. **Cells.**  A kept blob is occupied, and so is every pixel within
   ``grow_m`` of it (or the square root of its area, when smaller: a speck of
   white soil between trees reaches less far than a roof) that the tree
   ensemble (before the bright-ground rule) called an obstacle: the rest of
   the roof, its shaded half, the wall.

The settings are chosen by nested leave-one-tile-out with the fusion stage's
other settings (``scripts/map_eval.py``); the README gives the figures.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np

from .errors import finite, rule_from_mapping

__all__ = ["StructureRule", "structure_mask", "structure_seeds"]

_UPPER = {"neutral_chroma": 1.0, "neutral_contrast": 10.0, "background_m": 100.0, "neutral_luminance": 1.0, "red_hue": 60.0, "red_chroma": 1.0,
          "water_margin": 1.0, "water_luminance": 1.0, "min_area": 10000.0, "max_area": 10000.0,
          "max_side": 100.0, "edge": 10.0, "grow_m": 10.0}


@dataclass(frozen=True)
class StructureRule:
    """Parameters of :func:`structure_mask` (luminance and chroma 0-1, hue in degrees, lengths in metres,
    areas in m², ``edge`` in band value (0-1) per metre)."""

    neutral_chroma: float = 0.06
    neutral_contrast: float = 0.5
    background_m: float = 30.0
    neutral_luminance: float = 0.45
    red_hue: float = 26.0
    red_chroma: float = 0.10
    water_margin: float = 0.0
    water_luminance: float = 0.30
    min_area: float = 2.0
    max_area: float = 3000.0
    max_side: float = 40.0
    edge: float = 0.12
    grow_m: float = 2.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not finite(v) or v < 0:
                raise ValueError(f"structure {f.name} == {v!r}, must be a finite number >= 0")
            if v > _UPPER[f.name]:
                raise ValueError(f"structure {f.name} == {v!r}, must be at most {_UPPER[f.name]:g}")
        if self.min_area >= self.max_area:
            raise ValueError("structure min_area must be less than max_area")
        for name in ("max_side", "background_m"):
            if getattr(self, name) <= 0:
                raise ValueError(f"structure {name} == {getattr(self, name)!r}, must be > 0")

    @property
    def reach_m(self) -> float:
        """How far (m) the rule reads beyond a pixel it marks: a whole blob and its growth."""
        return self.max_side + self.grow_m + self.background_m / 2 + 1.0

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "StructureRule":
        return rule_from_mapping(cls, d, "structure")


def _averaged(image: np.ndarray, f: int) -> np.ndarray:
    img = np.asarray(image)
    if f > 1:
        H, W = img.shape[:2]
        h, w = -(-H // f), -(-W // f)
        if (h * f, w * f) != (H, W):
            img = cv2.copyMakeBorder(img, 0, h * f - H, 0, w * f - W, cv2.BORDER_REPLICATE)
        img = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA)
    return img.astype(np.float32) * np.float32(1 / 255)


def _decimation(resolution: float) -> int:
    return 2 if resolution < 0.4 else 1


def _upsampled(a: np.ndarray, f: int, shape: tuple[int, int]) -> np.ndarray:
    if f == 1:
        return a
    H, W = shape
    up = cv2.resize(a.view(np.uint8), (a.shape[1] * f, a.shape[0] * f), interpolation=cv2.INTER_NEAREST)
    return up[:H, :W].view(bool)


def _kept_blobs(image: np.ndarray, rule: StructureRule, resolution: float, valid) -> tuple[np.ndarray, np.ndarray, int]:
    """(kept blobs on the averaged grid as bool, each blob's area in m² by label there (0 elsewhere),
    the decimation)."""
    f = _decimation(resolution)
    res = resolution * f
    R, G, B = cv2.split(_averaged(image, f))
    L = cv2.addWeighted(R, 0.299, G, 0.587, 0.0)
    L = cv2.scaleAdd(B, 0.114, L)
    mx = cv2.max(cv2.max(R, G), B)
    chroma = mx - cv2.min(cv2.min(R, G), B)
    bright = L > np.float32(rule.neutral_luminance)
    k = 2 * int(round(rule.background_m / (2 * res))) + 1
    bright_f = bright.astype(np.float32)
    ground = cv2.boxFilter(chroma * bright_f, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    ground /= np.maximum(cv2.boxFilter(bright_f, -1, (k, k), borderType=cv2.BORDER_REFLECT), np.float32(1e-3))
    del bright_f
    cand = bright & (chroma < np.float32(rule.neutral_chroma)) & (chroma < np.float32(rule.neutral_contrast) * ground)
    del ground, bright
    # hue of a red-largest pixel: 60 (G - B) / chroma degrees from red
    cand |= (R >= mx) & (chroma > np.float32(rule.red_chroma)) \
        & (cv2.absdiff(G, B) * np.float32(60.0) < np.float32(rule.red_hue) * chroma)
    cand |= (B > cv2.max(R, G) + np.float32(rule.water_margin)) & (L > np.float32(rule.water_luminance))
    del mx, chroma
    if valid is not None:
        cand &= _averaged(np.asarray(valid, np.uint8) * np.uint8(255), f) > np.float32(0.999)
    seeds = cv2.morphologyEx(cand.view(np.uint8), cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3)))
    del cand
    n, lab, st, _ = cv2.connectedComponentsWithStats(seeds, connectivity=8)
    area = st[:, cv2.CC_STAT_AREA] * (res * res)
    side = np.maximum(st[:, cv2.CC_STAT_WIDTH], st[:, cv2.CC_STAT_HEIGHT]) * res
    ok = (area >= rule.min_area) & (area <= rule.max_area) & (side <= rule.max_side)
    ok[0] = False
    if not ok.any():
        return np.zeros(seeds.shape, bool), np.zeros(seeds.shape, np.float32), f
    # the edge strength: the RMS over the bands of their gradient magnitudes (a grey roof on soil of its own
    # brightness has an edge in colour, not in luminance), on the edge band: pixels within one pixel of a
    # blob's outline, inside or out, each given its blob
    square = np.ones((3, 3), np.uint8)
    band = cv2.dilate(seeds, square) > cv2.erode(seeds, square)
    owner = cv2.dilate(lab.astype(np.float32), square)  # outside pixels take a neighbour's label
    inside = seeds > 0
    owner[inside] = lab[inside]
    o = owner[band].astype(np.int32)
    sq = np.zeros(o.shape, np.float32)
    for plane in (R, G, B):
        gx = cv2.Sobel(plane, cv2.CV_32F, 1, 0, ksize=3)[band]
        gy = cv2.Sobel(plane, cv2.CV_32F, 0, 1, ksize=3)[band]
        sq += gx * gx
        sq += gy * gy
    grad = np.sqrt(sq * np.float32(1 / 3)) * np.float32(1 / (8 * res))  # band value per metre
    sums = np.bincount(o, weights=grad, minlength=n)
    counts = np.bincount(o, minlength=n)
    ok &= sums >= rule.edge * np.maximum(counts, 1)
    kept = ok[lab] & inside
    return kept, np.where(kept, area.astype(np.float32)[lab], np.float32(0)), f


def structure_seeds(image: np.ndarray, rule: StructureRule | None = None, *, resolution: float = 0.25,
                    valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the kept blobs of step 2 (see the module docstring), at full resolution."""
    kept, _, f = _kept_blobs(image, rule or StructureRule(), resolution, valid)
    return _upsampled(kept, f, np.asarray(image).shape[:2])


def structure_mask(image: np.ndarray, rule: StructureRule | None = None, *, resolution: float = 0.25,
                   obstacle: np.ndarray | None = None, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the structures' pixels (step 3 of the module docstring).

    ``obstacle`` is the (H, W) bool of pixels the tree ensemble called obstacles; None grows the
    blobs by ``grow_m`` everywhere.  The growth is measured on the averaged grid (0.5 m at 0.25 m/px).
    """
    rule = rule or StructureRule()
    shape = np.asarray(image).shape[:2]
    kept, area, f = _kept_blobs(image, rule, resolution, valid)
    seeds = _upsampled(kept, f, shape)
    if rule.grow_m <= 0 or not kept.any():
        return seeds
    # each pixel's distance to the nearest kept blob, and that blob's reach: min(grow_m, the square root
    # of its area), so a speck of white soil among trees does not spread as far as a roof
    res = resolution * f
    dist, comp = cv2.distanceTransformWithLabels((~kept).view(np.uint8), cv2.DIST_L2, 5,
                                                 labelType=cv2.DIST_LABEL_CCOMP)
    reach = np.zeros(int(comp.max()) + 1, np.float32)
    reach[comp[kept]] = np.minimum(np.float32(rule.grow_m), np.sqrt(area[kept])) / np.float32(res)
    near = dist <= reach[comp]
    near = _upsampled(near, f, shape)
    if obstacle is not None:
        near &= np.asarray(obstacle, bool)
    near |= seeds
    if valid is not None:
        near &= valid
    return near
