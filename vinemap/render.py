"""Pictures of results: probability heatmaps, class maps, overlays (pure arrays)."""

from __future__ import annotations

import numpy as np

__all__ = ["CLASS_COLOURS", "heatmap", "class_map_image", "overlay", "occupancy_image", "rows_image", "ROW_COLOURS"]

#: the paper's Fig. 7 colours (RGB)
CLASS_COLOURS = {
    "vineyard": (0, 200, 0),
    "trees": (0, 0, 255),
    "road": (255, 230, 0),
    "other": (230, 0, 0),
}
NODATA_COLOUR = (0, 0, 0)

# blue (low) -> cyan -> yellow (medium) -> red (high), as the paper's Fig. 5
_STOPS = np.array([0.0, 0.33, 0.5, 0.75, 1.0])
_COLOURS = np.array([[0, 0, 160], [0, 160, 255], [255, 255, 0], [255, 140, 0], [200, 0, 0]], float)


_HEAT_LUT = np.rint(np.stack([np.interp(np.linspace(0, 1, 1024), _STOPS, _COLOURS[:, i]) for i in range(3)],
                             axis=-1)).astype(np.uint8)


def heatmap(prob: np.ndarray) -> np.ndarray:
    """(M, N) probability in [0, 1] -> (M, N, 3) uint8 RGB (1024 levels); NaN -> black.

    Examples
    --------
    >>> heatmap(np.array([[0.0, 0.5, 1.0]]))
    array([[[  0,   0, 160],
            [255, 255,   0],
            [200,   0,   0]]], dtype=uint8)
    """
    p = np.asarray(prob, np.float32)
    idx = np.clip(np.nan_to_num(p, nan=0.0) * 1023.0 + 0.5, 0, 1023).astype(np.int16)
    out = _HEAT_LUT[idx]
    out[np.isnan(p)] = NODATA_COLOUR
    return out


def class_map_image(labels: np.ndarray, classes: tuple[str, ...]) -> np.ndarray:
    """(M, N) class indices (255 = unclassified) -> RGB in Fig. 7's colours."""
    lut = np.zeros((256, 3), np.uint8)
    for i, name in enumerate(classes):
        lut[i] = CLASS_COLOURS[name]
    return lut[np.asarray(labels, np.uint8)]


def overlay(image: np.ndarray, colours: np.ndarray, alpha: float = 0.45) -> np.ndarray:
    """Blend a colour picture over the RGB tile (row by row: no float copy of the tile)."""
    out = np.empty_like(image)
    a = np.float32(alpha)
    for r0 in range(0, image.shape[0], 512):
        sl = slice(r0, r0 + 512)
        mix = (1 - a) * image[sl].astype(np.float32) + a * colours[sl].astype(np.float32)
        np.rint(mix, out=mix)
        out[sl] = mix
    return out


def occupancy_image(grid: np.ndarray) -> np.ndarray:
    """(M, N) {-1, 0, 100} grid -> RGB: free white, occupied black, unknown grey."""
    lut = np.full((256, 3), 205, np.uint8)  # indexed by the int8 value's byte: -1 -> 255
    lut[0] = 254
    lut[100] = 0
    return lut[np.asarray(grid, np.int8).view(np.uint8)]


#: colours of the row picture (RGB)
ROW_COLOURS = {"row": (255, 40, 40), "corridor": (0, 230, 255), "parcel": (255, 230, 0), "unclear": (255, 0, 255)}


def rows_image(image: np.ndarray, grid: np.ndarray, result, *, scale: int = 1, step: int = 1) -> np.ndarray:
    """The tile with the row stage drawn on it, for a person to check at a glance.

    Occupied cells of measured vineyard are tinted dark red, free cells there
    light cyan; row centrelines are red lines, corridor mid-lines cyan,
    parcel outlines yellow (magenta for ``"unclear"`` parcels, which stay a
    whole obstacle).  ``scale`` enlarges the picture (nearest neighbour)
    before the lines are drawn; ``step`` subsamples a large tile first.
    """
    import cv2

    rgb = np.ascontiguousarray(image[::step, ::step, :3]).copy()
    grid = grid[::step, ::step]
    meas = result.measured[::step, ::step]
    occ = meas & (grid > 0)
    fre = meas & (grid == 0)
    for m, col, a in ((occ, (120, 0, 0), 0.45), (fre, (160, 255, 255), 0.35)):
        sel = rgb[m].astype(np.float32)
        rgb[m] = np.rint((1 - a) * sel + a * np.array(col, np.float32)).astype(np.uint8)
    if scale > 1:
        rgb = np.repeat(np.repeat(rgb, scale, 0), scale, 1)
    rgb = np.ascontiguousarray(rgb)
    s = float(scale) / step
    for p in result.parcels:
        m = np.zeros((p.mask.shape[0] + 2, p.mask.shape[1] + 2), np.uint8)
        m[1:-1, 1:-1] = p.mask
        contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        colour = ROW_COLOURS["unclear" if p.pattern == "unclear" else "parcel"]
        for c in contours:
            pts = (c[:, 0, :].astype(np.float32) - 1 + np.array([p.bbox[1], p.bbox[0]], np.float32) + 0.5) * s
            cv2.polylines(rgb, [np.round(pts).astype(np.int32)], True, colour, max(1, scale), cv2.LINE_AA)
    for ln in result.lines:
        pts = (ln.points[:, ::-1] + 0.5) * s
        cv2.polylines(rgb, [np.round(pts).astype(np.int32)], False, ROW_COLOURS[ln.kind], max(1, scale // 2),
                      cv2.LINE_AA)
    return rgb
