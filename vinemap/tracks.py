"""Tracks: long, straight, bright strips 3-10 m wide are free.

The fusion stage works on 1 m cells with cues up to 30 m wide, so a 4 m farm
track between two vineyards sits among cells that are mostly vineyard and
the edge of either parcel swells onto it.  This rule finds tracks by their
shape, on the image averaged to 1 m (``4 x 4`` pixels at 0.25 m/px):

1. **Bright.**  Cells brighter (luminance, 0-1) than their ``background_m``
   mean by ``contrast``: a gravel track beside vines, pines or stubble.
2. **Width.**  What survives an opening with a disk of ``min_width``
   (most vine inter-rows, 1.5-2 m of soil between rows, do not) and is not
   left by an opening with a disk of ``max_width`` (a whole bright field is
   no track).
3. **Length.**  What survives an opening with a straight line of
   ``length`` m at any of ``angles`` directions: roads and tracks run
   straight for tens of metres, patches of bare soil do not.

The strips, grown by ``grow`` m, are free where the fusion stage's obstacle
probability is below ``keep_above`` (a strip deep inside a parcel, where the
stage is sure, stays as it is: headlands and missing rows are labelled as
the parcel).  Measured by leave-one-tile-out (``scripts/map_eval.py``; the
README's table has each rule's share): with the shipped recipe roads come out
free 0.914 pooled, 0.820 with no rules.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import cv2
import numpy as np

from .errors import finite, rule_from_mapping

__all__ = ["TrackRule", "track_mask"]


@dataclass(frozen=True)
class TrackRule:
    """Parameters of :func:`track_mask` (lengths in metres)."""

    contrast: float = 0.04
    background_m: float = 15.0
    min_width: float = 2.0
    max_width: float = 10.0
    length: float = 40.0
    angles: int = 16
    grow: float = 1.0
    keep_above: float = 0.98
    cell_m: float = 1.0

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name == "angles":
                if isinstance(v, bool) or not isinstance(v, int) or not 4 <= v <= 32:
                    raise ValueError(f"track angles == {v!r}, must be an integer in 4..32")
                continue
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not finite(v) or v < 0:
                raise ValueError(f"track {f.name} == {v!r}, must be a finite number >= 0")
        if not 0 < self.min_width < self.max_width or self.cell_m <= 0 or self.length <= 0:
            raise ValueError("track widths must satisfy 0 < min_width < max_width, and cell_m, length > 0")
        if not 0 < self.keep_above <= 1:
            raise ValueError(f"track keep_above == {self.keep_above!r}, must be in (0, 1]")
        # bounds that keep the kernels small (a file is data: no parameter may make a build hang)
        for name, hi in _UPPER.items():
            v = getattr(self, name)
            if v > hi:
                raise ValueError(f"track {name} == {v!r}, must be at most {hi:g}")
        if self.cell_m < 0.05:
            raise ValueError(f"track cell_m == {self.cell_m!r}, must be at least 0.05 (m)")

    @property
    def reach_m(self) -> float:
        """How far (m) the rule reads around a pixel: the background's half width, the wide opening
        (its erosion and dilation), the line opening (half its length each way), the growth and a cell."""
        return self.background_m / 2 + self.max_width + self.length + self.grow + self.cell_m

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "TrackRule":
        return rule_from_mapping(cls, d, "track")


_UPPER = {"contrast": 1.0, "background_m": 60.0, "min_width": 30.0, "max_width": 30.0, "length": 80.0,
          "grow": 5.0, "cell_m": 4.0}


def cell_luminance(img: np.ndarray, valid: np.ndarray | None, f: int, shape: tuple[int, int], k: int):
    """Luminance (0-1) of each ``f`` x ``f`` cell of ``img`` (padded to ``shape`` cells), its ``k`` x ``k``
    cell background mean, and each cell's valid share (None when every pixel is valid).

    With no-data pixels, both means are over valid pixels only.
    """
    h, w = shape
    if valid is None or bool(np.all(valid)):
        s = cv2.resize(img, (w, h), interpolation=cv2.INTER_AREA) if f > 1 else img
        s = s.astype(np.float32) * np.float32(1 / 255)
        L = s[..., 0] * np.float32(0.299) + s[..., 1] * np.float32(0.587) + s[..., 2] * np.float32(0.114)
        del s
        return L, cv2.boxFilter(L, -1, (k, k), borderType=cv2.BORDER_REFLECT), None
    L, v = _valid_means(img, valid, f, shape)
    bg = cv2.boxFilter(L * v, -1, (k, k), borderType=cv2.BORDER_REFLECT)
    bg /= np.maximum(cv2.boxFilter(v, -1, (k, k), borderType=cv2.BORDER_REFLECT), np.float32(1e-6))
    return L, bg, v


def _valid_means(img: np.ndarray, valid: np.ndarray, f: int, shape: tuple[int, int]):
    """Luminance (0-1) means over the valid pixels of each f x f cell, and each cell's valid share."""
    h, w = shape
    vm = np.asarray(valid, np.float32)
    if vm.shape != (h * f, w * f):
        vm = cv2.copyMakeBorder(vm, 0, h * f - vm.shape[0], 0, w * f - vm.shape[1], cv2.BORDER_CONSTANT, value=0)
    rgb = img.astype(np.float32)
    L = (rgb[..., 0] * np.float32(0.299) + rgb[..., 1] * np.float32(0.587) + rgb[..., 2] * np.float32(0.114))
    del rgb
    L *= np.float32(1 / 255)
    L *= vm
    if f > 1:
        L = cv2.resize(L, (w, h), interpolation=cv2.INTER_AREA)
        vm = cv2.resize(vm, (w, h), interpolation=cv2.INTER_AREA)
    L /= np.maximum(vm, np.float32(1e-6))
    return L, vm


def _disk(r: int) -> np.ndarray:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))


def _line(n: int, angle: float) -> np.ndarray:
    k = np.zeros((n, n), np.uint8)
    c = (n - 1) / 2
    dx, dy = math.cos(angle) * c, math.sin(angle) * c
    cv2.line(k, (int(round(c - dx)), int(round(c - dy))), (int(round(c + dx)), int(round(c + dy))), 1, 1)
    return k


def track_mask(image: np.ndarray, rule: TrackRule | None = None, *, resolution: float = 0.25,
               valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) bool: the pixels of the tracks in ``image`` (RGB) by ``rule`` (see the module's text).

    With ``valid`` (H, W bool), no-data pixels take no part: the cell means and the background
    are means over valid pixels only, and a cell that is mostly no-data is never a track (a
    straight edge of black no-data would otherwise make the valid strip beside it "bright").
    """
    rule = rule or TrackRule()
    img = np.asarray(image)
    H, W = img.shape[:2]
    f = max(1, int(round(rule.cell_m / resolution)))
    h, w = -(-H // f), -(-W // f)
    if (h * f, w * f) != (H, W):
        img = cv2.copyMakeBorder(img, 0, h * f - H, 0, w * f - W, cv2.BORDER_REPLICATE)
    rm = resolution * f
    L, bg, v = cell_luminance(img, valid, f, (h, w), int(round(rule.background_m / rm)) | 1)
    bright = L > bg + np.float32(rule.contrast)
    if v is not None:
        bright &= v >= np.float32(0.5)
    bright = bright.astype(np.uint8)
    del L, bg, v
    narrow = cv2.morphologyEx(bright, cv2.MORPH_OPEN, _disk(max(1, int(round(rule.min_width / 2 / rm)))))
    wide = cv2.morphologyEx(bright, cv2.MORPH_OPEN, _disk(max(1, int(round(rule.max_width / 2 / rm)))))
    narrow &= 1 - wide
    n = int(round(rule.length / rm)) | 1
    lines = np.zeros_like(narrow)
    for i in range(rule.angles):
        lines |= cv2.morphologyEx(narrow, cv2.MORPH_OPEN, _line(n, math.pi * i / rule.angles))
    g = int(round(rule.grow / rm))
    if g:
        lines = cv2.dilate(lines, _disk(g))
    return np.repeat(np.repeat(lines.astype(bool), f, 0), f, 1)[:H, :W]
