"""Occupancy grids from probability and class maps.

Every function here is pure: it takes arrays and returns a new ``int8`` grid
with the ROS ``nav_msgs/OccupancyGrid`` cell values

====  ==========
-1    unknown
0     free
100   occupied
====  ==========

Grids are kept in *image order*: row 0 is the top (northern) row, as in the
probability map and in the PGM file.  The vertical flip to the OccupancyGrid
order (``data[0]`` = bottom-left cell) happens only in :mod:`vinemap.io.mapfile`.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import cv2
import numpy as np

from .errors import UsageError
from .grid import FREE, OCCUPIED, UNKNOWN, check_grid

__all__ = [
    "UNKNOWN",
    "FREE",
    "OCCUPIED",
    "occupancy_from_probability",
    "occupancy_from_classes",
    "remove_specks",
    "downsample_occupancy",
]


# --------------------------------------------------------------------------- checks


def _check_unit_interval(name: str, value) -> float:
    """Return *value* as a float in [0, 1], else raise a UsageError naming it."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise UsageError(f"{name} == {value!r}, must be a number in [0, 1].")
    value = float(value)
    if not 0.0 <= value <= 1.0:  # also rejects NaN
        raise UsageError(f"{name} == {value}, must be in [0, 1].")
    return value


def _check_thresholds(occupied_thresh, free_thresh) -> tuple[float, float]:
    occupied_thresh = _check_unit_interval("occupied_thresh", occupied_thresh)
    free_thresh = _check_unit_interval("free_thresh", free_thresh)
    if not free_thresh < occupied_thresh:
        raise UsageError(
            f"free_thresh == {free_thresh}, must be < occupied_thresh == {occupied_thresh}."
        )
    return occupied_thresh, free_thresh


def _check_2d(name: str, array) -> np.ndarray:
    array = np.asarray(array)
    if array.ndim != 2:
        raise UsageError(f"{name}: should be a 2-D (M, N) array, got shape {array.shape}.")
    return array


def _check_valid(valid, shape: tuple[int, ...]) -> np.ndarray | None:
    if valid is None:
        return None
    valid = np.asarray(valid)
    if valid.dtype != np.bool_:
        raise UsageError(f"valid: should be a boolean (M, N) mask, got dtype {valid.dtype}.")
    if valid.shape != shape:
        raise UsageError(f"valid: shape {valid.shape} does not match the map shape {shape}.")
    return valid


def _check_count(name: str, value, *, min_value: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise UsageError(f"{name} == {value!r}, must be an integer >= {min_value}.")
    value = int(value)
    if value < min_value:
        raise UsageError(f"{name} == {value}, must be >= {min_value}.")
    return value


# --------------------------------------------------------------------------- conversions


def occupancy_from_probability(
    prob,
    *,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.196,
    valid=None,
) -> np.ndarray:
    """Threshold an occupancy-probability map into a trinary occupancy grid.

    Parameters
    ----------
    prob : (M, N) array of float
        Probability that each cell is occupied (an obstacle such as a vine
        row), in [0, 1], image order (row 0 = top = north).  NaN cells become
        unknown.
    occupied_thresh : float, optional
        Cells with ``prob >= occupied_thresh`` are occupied (100).
    free_thresh : float, optional
        Cells with ``prob <= free_thresh`` are free (0).  Must be smaller than
        `occupied_thresh`; cells in between are unknown (-1).
    valid : (M, N) array of bool, optional
        False marks no-data cells (outside the raster footprint); they become
        unknown whatever their probability and are not range-checked.

    Returns
    -------
    grid : (M, N) array of int8
        Values in {-1, 0, 100}.

    Raises
    ------
    UsageError
        A threshold is outside [0, 1] or ``free_thresh >= occupied_thresh``;
        `prob` is not 2-D or holds (valid) values outside [0, 1]; `valid` is
        not a boolean mask of the same shape.

    Notes
    -----
    The comparisons are inclusive, as in nav2 ``map_io.cpp`` (jazzy and
    later).  ROS 1 ``map_server`` and nav2 humble compare strictly when they
    *load* an image (see :func:`vinemap.io.mapfile.read_map`); the canonical
    PGM values written by :func:`vinemap.io.mapfile.write_map` load the same
    under both rules.  The comparisons are made in the precision of `prob`
    (a float32 map is compared with ``float32(occupied_thresh)``).

    Examples
    --------
    >>> import numpy as np
    >>> occupancy_from_probability(np.array([[0.0, 0.196, 0.5], [0.65, 0.9, np.nan]]))
    array([[  0,   0,  -1],
           [100, 100,  -1]], dtype=int8)
    """
    occupied_thresh, free_thresh = _check_thresholds(occupied_thresh, free_thresh)
    prob = _check_2d("prob", prob)
    if prob.dtype == np.bool_ or not np.issubdtype(prob.dtype, np.number):
        raise UsageError(f"prob: should be a float probability map, got dtype {prob.dtype}.")
    if not np.issubdtype(prob.dtype, np.floating):
        prob = prob.astype(np.float64)
    valid = _check_valid(valid, prob.shape)
    outside = (prob < 0) | (prob > 1)  # NaN compares False: NaN is not "outside"
    if valid is not None:
        outside &= valid
    if outside.any():
        raise UsageError(
            f"prob: probabilities must lie in [0, 1], found {prob[outside].flat[0]}; "
            "mark no-data cells with `valid` instead."
        )
    occ = prob.dtype.type(occupied_thresh)
    free = prob.dtype.type(free_thresh)
    grid = np.full(prob.shape, UNKNOWN, dtype=np.int8)
    grid[prob <= free] = FREE
    grid[prob >= occ] = OCCUPIED
    if valid is not None:
        grid[~valid] = UNKNOWN
    return grid


def occupancy_from_classes(
    class_map,
    confidence,
    *,
    classes: Sequence[str],
    occupied_classes: Sequence[str] = ("vineyard", "trees"),
    free_classes: Sequence[str] = ("road", "other"),
    min_confidence: float = 0.5,
    valid=None,
) -> np.ndarray:
    """Map a per-cell class label map onto occupancy values.

    Parameters
    ----------
    class_map : (M, N) array of int
        Index into `classes` of each cell's predicted class, image order.
    confidence : (M, N) array of float
        Confidence of each prediction (for example the winning class
        probability), in [0, 1].  NaN counts as unconfident.
    classes : sequence of str
        Class names, in index order (e.g. a classifier's ``classes_``).
    occupied_classes : sequence of str, optional
        Names whose cells become occupied (100).
    free_classes : sequence of str, optional
        Names whose cells become free (0).  Must not overlap `occupied_classes`.
        Classes in neither set become unknown (-1).
    min_confidence : float, optional
        Cells whose confidence is below this become unknown.
    valid : (M, N) array of bool, optional
        False marks no-data cells; they become unknown and are not checked.

    Returns
    -------
    grid : (M, N) array of int8
        Values in {-1, 0, 100}.

    Raises
    ------
    UsageError
        An occupied or free class name is not in `classes`, or is in both
        sets; `class_map` holds an index outside ``range(len(classes))``; the
        arrays' shapes differ; `min_confidence` is outside [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> classes = ("vineyard", "road", "water")
    >>> occupancy_from_classes(np.array([[0, 1, 2]]), np.array([[0.9, 0.8, 0.9]]),
    ...                        classes=classes, occupied_classes=("vineyard",),
    ...                        free_classes=("road",))
    array([[100,   0,  -1]], dtype=int8)
    >>> occupancy_from_classes(np.array([[0, 1, 2]]), np.array([[0.4, 0.8, 0.9]]),
    ...                        classes=classes, occupied_classes=("vineyard",),
    ...                        free_classes=("road",))
    array([[-1,  0, -1]], dtype=int8)
    """
    if isinstance(classes, str) or not all(isinstance(c, str) for c in classes):
        raise UsageError("classes: should be a sequence of class names (strings).")
    classes = tuple(classes)
    if len(set(classes)) != len(classes):
        raise UsageError(f"classes: names must be unique, got {classes}.")
    for name, chosen in (("occupied_classes", occupied_classes), ("free_classes", free_classes)):
        if isinstance(chosen, str):
            raise UsageError(f"{name}: should be a sequence of class names, not the string {chosen!r}.")
        unknown = [c for c in chosen if c not in classes]
        if unknown:
            raise UsageError(f"{name}: unknown class name(s) {unknown}; known classes are {list(classes)}.")
    both = sorted(set(occupied_classes) & set(free_classes))
    if both:
        raise UsageError(f"occupied_classes and free_classes both contain {both}.")
    min_confidence = _check_unit_interval("min_confidence", min_confidence)

    class_map = _check_2d("class_map", class_map)
    if class_map.dtype == np.bool_ or not np.issubdtype(class_map.dtype, np.integer):
        raise UsageError(f"class_map: should be an integer label map, got dtype {class_map.dtype}.")
    confidence = _check_2d("confidence", confidence)
    if confidence.shape != class_map.shape:
        raise UsageError(
            f"confidence: shape {confidence.shape} does not match class_map shape {class_map.shape}."
        )
    valid = _check_valid(valid, class_map.shape)
    out_of_range = (class_map < 0) | (class_map >= len(classes))
    if valid is not None:
        out_of_range &= valid
    if out_of_range.any():
        raise UsageError(
            f"class_map: labels must be in 0..{len(classes) - 1} (indices into classes), "
            f"found {class_map[out_of_range].flat[0]}."
        )

    lut = np.full(len(classes), UNKNOWN, dtype=np.int8)
    lut[[classes.index(c) for c in occupied_classes]] = OCCUPIED
    lut[[classes.index(c) for c in free_classes]] = FREE
    grid = lut[np.clip(class_map, 0, len(classes) - 1)]
    grid[~(np.asarray(confidence, dtype=np.float64) >= min_confidence)] = UNKNOWN
    if valid is not None:
        grid[~valid] = UNKNOWN
    return grid


# --------------------------------------------------------------------------- clean-up


#: grids larger than this many cells a side are cleaned block by block (same result, bounded memory)
SPECK_BLOCK = 4096


def remove_specks(grid, min_cells: int, *, out: np.ndarray | None = None) -> np.ndarray:
    """Remove small obstacle specks and fill small holes in obstacles.

    Two passes, both with 8-connectivity:

    1. every occupied connected component with fewer than `min_cells` cells
       becomes free;
    2. then every free connected component with fewer than `min_cells` cells
       that is enclosed by occupied cells (it touches neither an unknown cell
       nor the edge of the raster) becomes occupied.

    Unknown cells never change.  Speck removal runs first, so a small ring of
    obstacle around a small hole disappears instead of becoming a solid block.

    Parameters
    ----------
    grid : (M, N) array of int
        Occupancy grid with values in {-1, 0, 100}.
    min_cells : int
        Smallest component size kept, in cells; 0 or 1 return the grid
        unchanged.
    out : (M, N) int8 array, optional
        Where to write the result (may be ``grid`` itself); default: a new
        grid.

    Returns
    -------
    grid : (M, N) array of int8
        A new grid (or ``out``).

    Notes
    -----
    A grid larger than :data:`SPECK_BLOCK` cells a side is processed in
    blocks whose windows add ``min_cells`` cells on each side: a component
    smaller than ``min_cells`` cells lies wholly inside the window of every
    block it touches, and one that reaches a window's cut edge has more
    cells than that, so the result is the same as for the whole grid while
    the labels in memory are those of one window.

    Raises
    ------
    UsageError
        `min_cells` is negative or not an integer, or `grid` holds other values.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.array([[100, 0, 0, 0],
    ...               [0,   0, 0, 100],
    ...               [0,   0, 0, 100]], dtype=np.int8)
    >>> remove_specks(g, 2)
    array([[  0,   0,   0,   0],
           [  0,   0,   0, 100],
           [  0,   0,   0, 100]], dtype=int8)
    >>> remove_specks(np.array([[100, 100, 100], [100, 0, 100], [100, 100, 100]]), 2)
    array([[100, 100, 100],
           [100, 100, 100],
           [100, 100, 100]], dtype=int8)
    """
    checked = check_grid(grid, allow_empty=True)
    min_cells = _check_count("min_cells", min_cells, min_value=0)
    if out is None:
        out = checked.copy()
    elif out is not checked:
        out[...] = checked
    if min_cells <= 1 or out.size == 0:
        return out
    windows = _speck_windows(out.shape, min_cells)
    # every block's pass 1 before any pass 2: the holes are judged after the specks are gone
    for (r0, r1, c0, c1), core, dst in windows:  # 1. occupied specks -> free
        win = out[r0:r1, c0:c1]
        _, labels, stats, _ = cv2.connectedComponentsWithStats((win == OCCUPIED).astype(np.uint8), connectivity=8)
        small = stats[:, cv2.CC_STAT_AREA] < min_cells
        small[0] = False  # label 0 is the background (not occupied)
        if small.any():
            view = out[dst]
            view[small[labels[core]]] = FREE
    for (r0, r1, c0, c1), core, dst in windows:  # 2. small free holes enclosed by obstacles -> occupied
        win = out[r0:r1, c0:c1]
        n, labels, stats, _ = cv2.connectedComponentsWithStats((win == FREE).astype(np.uint8), connectivity=8)
        fill = stats[:, cv2.CC_STAT_AREA] < min_cells
        fill[0] = False
        if not fill.any():
            continue
        open_ = np.zeros(n, dtype=bool)  # components touching unknown cells or the window's edge
        near_unknown = cv2.dilate((win == UNKNOWN).astype(np.uint8), np.ones((3, 3), np.uint8))
        open_[labels[near_unknown.astype(bool)]] = True
        for edge in (labels[0, :], labels[-1, :], labels[:, 0], labels[:, -1]):
            open_[edge] = True
        fill &= ~open_
        if fill.any():
            view = out[dst]
            view[fill[labels[core]]] = OCCUPIED
    return out


def _speck_windows(shape: tuple[int, int], min_cells: int) -> list:
    """``remove_specks``' windows: ((r0, r1, c0, c1) window, its core inside it, the core in the grid)."""
    H, W = shape
    block = SPECK_BLOCK
    if max(H, W) <= block or min_cells > block // 4:
        return [((0, H, 0, W), (slice(None), slice(None)), (slice(0, H), slice(0, W)))]
    h = min_cells  # a component reaching the window's cut edge from the block has > min_cells cells
    windows = []
    for a in range(0, H, block):
        b = min(H, a + block)
        for c in range(0, W, block):
            d = min(W, c + block)
            r0, r1, c0, c1 = max(0, a - h), min(H, b + h), max(0, c - h), min(W, d + h)
            windows.append(((r0, r1, c0, c1), (slice(a - r0, b - r0), slice(c - c0, d - c0)),
                            (slice(a, b), slice(c, d))))
    return windows


def downsample_occupancy(grid, factor: int) -> np.ndarray:
    """Aggregate an occupancy grid by an integer factor, conservatively.

    A coarse cell covers a ``factor x factor`` block of fine cells and is

    - occupied if *any* of its fine cells is occupied (thin vine rows and
      isolated obstacles survive);
    - free only if *all* of its fine cells are free;
    - unknown otherwise.

    When the grid size is not a multiple of `factor`, the partial blocks at
    the right and bottom edges are kept and judged on their in-raster cells
    only, so the output has ``ceil(M / factor)`` rows and ``ceil(N / factor)``
    columns.

    Parameters
    ----------
    grid : (M, N) array of int
        Occupancy grid with values in {-1, 0, 100}, image order.
    factor : int
        Block size, >= 1 (1 returns a copy).

    Returns
    -------
    coarse : (ceil(M / factor), ceil(N / factor)) array of int8

    Raises
    ------
    UsageError
        `factor` is not an integer >= 1, or `grid` holds other values.

    Notes
    -----
    The coarse grid keeps the *top-left* corner of the fine grid (as a
    GeoTIFF transform does), and its resolution is ``factor * resolution``.
    With a ragged bottom edge the coarse grid reaches below the fine one, so
    the map origin (its lower-left corner) moves down:
    ``origin_y_coarse = origin_y + (M - ceil(M / factor) * factor) * resolution``;
    ``origin_x`` is unchanged.

    Examples
    --------
    >>> import numpy as np
    >>> g = np.array([[0, 0, 0,   0, 0],
    ...               [0, 0, 0, 100, 0],
    ...               [0, 0, 0,  -1, 0]], dtype=np.int8)
    >>> downsample_occupancy(g, 2)
    array([[  0, 100,   0],
           [  0,  -1,   0]], dtype=int8)
    """
    grid = check_grid(grid, allow_empty=True)
    factor = _check_count("factor", factor, min_value=1)
    if factor == 1:
        return grid.copy()
    rows, cols = grid.shape
    crows, ccols = -(-rows // factor), -(-cols // factor)
    # block-wise "any" by reduceat over each block's start: no padding to factor x factor, so the memory is
    # that of the grid whatever the factor (a partial block is judged on its in-raster cells only)
    r0, c0 = np.arange(crows) * factor, np.arange(ccols) * factor

    def block_any(mask):
        m = np.logical_or.reduceat(mask, r0, axis=0)
        return np.logical_or.reduceat(m, c0, axis=1)

    occupied = block_any(grid == OCCUPIED)
    not_free = block_any(grid != FREE)
    coarse = np.full((crows, ccols), FREE, dtype=np.int8)
    coarse[not_free] = UNKNOWN
    coarse[occupied] = OCCUPIED
    return coarse
