"""Pictures of results: probability heatmaps, class maps, overlays (pure arrays)."""

from __future__ import annotations

import numpy as np

__all__ = ["CLASS_COLOURS", "heatmap", "class_map_image", "overlay", "occupancy_image", "rows_image", "ROW_COLOURS",
           "legend_strip", "INFLATED_COLOUR", "HEAT_PALETTE", "heatmap_index", "class_palette", "occupancy_gray",
           "picture_rgb"]

#: class colours (RGB): what a ground robot must not drive into is dark and saturated (vineyard purple,
#: trees dark green), where it can drive is light (road amber, other land light grey), so a class map
#: reads as obstacle / free at a glance; the label masks' pictures in the README use the same colours
CLASS_COLOURS = {
    "vineyard": (150, 0, 150),
    "trees": (0, 110, 0),
    "road": (255, 200, 0),
    "other": (215, 215, 215),
    # a traversability map's classes (vinemap.pipeline.MAP_CLASSES): free as other land, obstacles as trees
    "free": (215, 215, 215),
    "obstacle": (0, 110, 0),
}
#: cells that are free in the map but closer to an obstacle than the robot radius (path overlays)
INFLATED_COLOUR = (255, 60, 160)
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


#: the palette of :func:`heatmap_index` pictures: 255 levels of :func:`heatmap`'s colours (index ``i`` is the
#: probability ``i / 254``), then no-data black at index 255
HEAT_PALETTE = np.concatenate([
    np.rint(np.stack([np.interp(np.linspace(0, 1, 255), _STOPS, _COLOURS[:, i]) for i in range(3)], axis=-1)),
    [NODATA_COLOUR]]).astype(np.uint8)


def heatmap_index(prob: np.ndarray) -> np.ndarray:
    """(M, N) probability in [0, 1] -> (M, N) uint8 index into :data:`HEAT_PALETTE` (NaN -> 255, black).

    The pictures that ``build`` and ``segment`` write are palette PNGs of
    these indices: one byte a pixel, so they encode 3x faster than RGB.

    Examples
    --------
    >>> heatmap_index(np.array([[0.0, 0.5, 1.0, np.nan]]))
    array([[  0, 127, 254, 255]], dtype=uint8)
    >>> HEAT_PALETTE[[0, 127, 254, 255]]
    array([[  0,   0, 160],
           [255, 255,   0],
           [200,   0,   0],
           [  0,   0,   0]], dtype=uint8)
    """
    p = np.asarray(prob, np.float32)
    idx = np.clip(np.nan_to_num(p, nan=0.0) * np.float32(254.0) + np.float32(0.5), 0, 254).astype(np.uint8)
    idx[np.isnan(p)] = 255
    return idx


def class_palette(classes: tuple[str, ...]) -> np.ndarray:
    """(256, 3) uint8 palette of class-index pictures: class ``i`` in :data:`CLASS_COLOURS`, the rest (255 =
    unclassified) black, so ``class_palette(classes)[labels]`` is :func:`class_map_image`."""
    lut = np.zeros((256, 3), np.uint8)
    for i, name in enumerate(classes):
        lut[i] = CLASS_COLOURS[name]
    return lut


def occupancy_gray(grid: np.ndarray) -> np.ndarray:
    """(M, N) {-1, 0, 100} grid -> (M, N) uint8 grey as in the map's PGM: free 254, occupied 0, unknown 205."""
    lut = np.full(256, 205, np.uint8)
    lut[0] = 254
    lut[100] = 0
    return lut[np.asarray(grid, np.int8).view(np.uint8)]


def picture_rgb(pixels: np.ndarray, palette: np.ndarray | None = None) -> np.ndarray:
    """(M, N, 3) RGB of a picture as the PNG shows it: an (M, N) index with its ``palette``, an (M, N) grey
    picture (no palette) or an RGB one (returned as it is)."""
    pixels = np.asarray(pixels)
    if pixels.ndim == 3:
        return pixels
    if palette is not None:
        return np.asarray(palette, np.uint8)[pixels]
    return np.repeat(pixels[..., None], 3, axis=-1)


def class_map_image(labels: np.ndarray, classes: tuple[str, ...]) -> np.ndarray:
    """(M, N) class indices (255 = unclassified) -> RGB in Fig. 7's colours."""
    return class_palette(classes)[np.asarray(labels, np.uint8)]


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


def legend_strip(width: int, items, *, title: str = "") -> np.ndarray:
    """An RGB band ``width`` px wide naming each colour: ``items`` is a sequence of (label, (r, g, b)).

    Swatches and labels are laid out left to right, wrapping onto more lines
    as needed (OpenCV's Hershey font, black on white).
    """
    import cv2

    font, scale, thick = cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1
    line_h, sw, pad = 22, 14, 8
    entries = ([(title, None)] if title else []) + list(items)
    lines, line, x = [], [], pad
    for label, colour in entries:
        (tw, _), _ = cv2.getTextSize(label, font, scale, thick)
        need = (sw + 6 if colour is not None else 0) + tw + 2 * pad
        if line and x + need > width:
            lines.append(line)
            line, x = [], pad
        line.append((x, label, colour))
        x += need
    if line:
        lines.append(line)
    band = np.full((len(lines) * line_h + 6, max(1, width), 3), 255, np.uint8)
    for k, entries_ in enumerate(lines):
        y = 4 + k * line_h
        for x0, label, colour in entries_:
            tx = x0
            if colour is not None:
                cv2.rectangle(band, (x0, y + 3), (x0 + sw, y + 3 + sw), tuple(int(c) for c in colour), -1)
                cv2.rectangle(band, (x0, y + 3), (x0 + sw, y + 3 + sw), (90, 90, 90), 1)
                tx = x0 + sw + 6
            cv2.putText(band, label, (tx, y + 15), font, scale, (0, 0, 0), thick, cv2.LINE_AA)
    return band
