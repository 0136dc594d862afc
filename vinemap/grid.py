"""The grid core: occupancy cell values, the one grid check, cell <-> world coordinates, the geotransform.

Every stage that holds an occupancy grid uses these: building (:mod:`vinemap.occupancy`), the map files
(:mod:`vinemap.io.mapfile`) and planning (:mod:`vinemap.planning`).  This module is pure and depends on
numpy and :mod:`vinemap.errors` only.

Cells
-----
An occupancy grid is an ``(H, W)`` integer array with the ROS ``nav_msgs/OccupancyGrid`` values
:data:`UNKNOWN` (-1), :data:`FREE` (0) and :data:`OCCUPIED` (100), in *image order*: row 0 is the top
(northern) row, the highest ``y``.  Planning also accepts the other occupancy values 1..99 as occupied.

Coordinates
-----------
The cell ``(row, col)`` centre lies at ``x = ox + (col + 0.5) * resolution`` and
``y = oy + (H - row - 0.5) * resolution``, where ``(ox, oy)`` is the lower-left corner of the raster (the
ROS ``origin``): :func:`cell_to_xy` and its inverse :func:`xy_to_cell`.  :func:`geotransform` is the same
frame as a GDAL geotransform (upper-left corner, north up).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import UsageError

__all__ = ["UNKNOWN", "FREE", "OCCUPIED", "CELL_VALUES", "check_grid", "cell_to_xy", "xy_to_cell",
           "geotransform"]

UNKNOWN = -1
FREE = 0
OCCUPIED = 100
#: the three values of a trinary occupancy grid
CELL_VALUES = (UNKNOWN, FREE, OCCUPIED)

#: rows per pass of the trinary value check: a bounded temporary mask, whatever the grid
_CHECK_CELLS = 1 << 24


def check_grid(grid, *, trinary: bool = True, allow_empty: bool = False, error=UsageError) -> np.ndarray:
    """The one check of an occupancy grid; returns it as ``int8`` (no copy when it already is).

    Parameters
    ----------
    grid : array_like
        A 2-D integer array.
    trinary : bool
        Cells must be exactly -1, 0 or 100 (maps, built grids).  With False, any value in -1..100 is
        accepted (1..100 occupied), as the planners read maps.
    allow_empty : bool
        Accept a grid with no row or no column.
    error : type
        The exception raised: :class:`~vinemap.errors.UsageError` for arguments,
        :class:`~vinemap.errors.MapFormatError` for map files.

    Raises
    ------
    error
        Not 2-D, not integers (bool is not), empty, or a value outside the allowed ones; the message
        names the problem and the first bad value.

    Examples
    --------
    >>> check_grid(np.array([[0, 100], [-1, 0]])).dtype
    dtype('int8')
    >>> check_grid(np.array([[0, 50]]))
    Traceback (most recent call last):
    ...
    vinemap.errors.UsageError: grid: cell values must be -1, 0 or 100, found 50
    >>> check_grid(np.array([[0, 50]]), trinary=False).tolist()
    [[0, 50]]
    """
    grid = np.asarray(grid)
    if grid.ndim != 2:
        raise error(f"grid: should be a 2-D (H, W) array, got shape {grid.shape}")
    if grid.dtype == np.bool_ or not np.issubdtype(grid.dtype, np.integer):
        raise error(f"grid: should be an integer occupancy grid, got dtype {grid.dtype} (cells hold integers: "
                    f"-1 unknown, 0 free, {'100' if trinary else '1..100'} occupied)")
    if not allow_empty and (grid.shape[0] == 0 or grid.shape[1] == 0):
        raise error(f"grid: should have at least one row and column, got shape {grid.shape}")
    if grid.size == 0:
        return grid.astype(np.int8, copy=False)
    if trinary:
        _check_trinary(grid, error)
    else:
        lo, hi = int(grid.min()), int(grid.max())
        if lo < -1 or hi > 100:
            raise error(f"grid: cell values must be in -1..100 (-1 unknown, 0 free, 1..100 occupied), "
                        f"found {lo if lo < -1 else hi}")
    return grid.astype(np.int8, copy=False)


def _check_trinary(grid: np.ndarray, error) -> None:
    step = max(1, _CHECK_CELLS // grid.shape[1])
    for r in range(0, grid.shape[0], step):
        part = grid[r:r + step]
        if part.dtype == np.int8:  # a 256-entry lookup is much faster than np.isin
            allowed = np.zeros(256, dtype=bool)
            allowed[np.array(CELL_VALUES, dtype=np.int8).view(np.uint8)] = True
            bad = ~allowed[part.view(np.uint8)]
        else:
            bad = ~((part == UNKNOWN) | (part == FREE) | (part == OCCUPIED))
        if bad.any():
            raise error(f"grid: cell values must be -1, 0 or 100, found {part[bad].flat[0]}")


# --------------------------------------------------------------------------- numbers of a map frame
def check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    """*value* as a finite float ``> 0`` (``>= 0`` with *allow_zero*), else a UsageError naming it."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} == {value!r}, must be a number.") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        op = ">=" if allow_zero else ">"
        raise UsageError(f"{name} == {value}, must be a finite number {op} 0.")
    return v


def check_origin(origin) -> tuple[float, float]:
    """``(ox, oy)`` of a map origin ``(x, y)`` or ``(x, y, 0)``; rotated maps are refused."""
    try:
        values = [float(v) for v in origin]
    except (TypeError, ValueError):
        raise UsageError(f"origin == {origin!r}, must be (x, y) or (x, y, yaw) in metres.") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise UsageError(f"origin == {origin!r}, must be 2 or 3 finite numbers (x, y[, yaw]).")
    if len(values) == 3 and values[2] != 0.0:
        raise UsageError(f"origin yaw == {values[2]}, must be 0: rotated maps are not supported.")
    return values[0], values[1]


# --------------------------------------------------------------------------- cell <-> world
def cell_to_xy(row, col, *, resolution: float, origin, shape) -> tuple[np.ndarray, np.ndarray]:
    """Map-frame metres of cell centres (or continuous cell coordinates).

    ``x = ox + (col + 0.5) * resolution``, ``y = oy + (H - row - 0.5) * resolution``.

    Parameters
    ----------
    row, col : array_like
        Cell indices; fractional values are continuous cell coordinates.
    resolution : float
        Metres per cell.
    origin : (x, y) or (x, y, 0)
        Lower-left corner of the raster in metres.
    shape : (H, W)
        Grid shape.

    Returns
    -------
    x, y : float arrays

    Examples
    --------
    >>> cell_to_xy([0, 3], [0, 5], resolution=0.5, origin=(10.0, 20.0, 0.0), shape=(4, 6))
    (array([10.25, 12.75]), array([21.75, 20.25]))
    """
    res = check_positive("resolution", resolution)
    ox, oy = check_origin(origin)
    h = int(shape[0])
    x = ox + (np.asarray(col, float) + 0.5) * res
    y = oy + (h - np.asarray(row, float) - 0.5) * res
    return x, y


def xy_to_cell(x, y, *, resolution: float, origin, shape) -> tuple[np.ndarray, np.ndarray]:
    """Cell ``(row, col)`` containing map-frame point(s) ``(x, y)``.

    ``col = floor((x - ox) / resolution)``,
    ``row = H - 1 - floor((y - oy) / resolution)``.  A point on a boundary
    between cells belongs to the cell on its upper right (higher ``x``,
    higher ``y``).  Results are not clipped: check them with
    ``0 <= row < H and 0 <= col < W``.  Inverse of :func:`cell_to_xy` on
    cell centres.

    Returns
    -------
    row, col : int64 arrays

    Examples
    --------
    >>> xy_to_cell([10.25, 12.75], [21.75, 20.0], resolution=0.5, origin=(10.0, 20.0, 0.0), shape=(4, 6))
    (array([0, 3]), array([0, 5]))
    """
    res = check_positive("resolution", resolution)
    ox, oy = check_origin(origin)
    h = int(shape[0])
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise UsageError("map coordinates must be finite numbers.")
    big = float(1 << 62)  # far outside any map, and castable: 1e308 m gives no overflow warning
    with np.errstate(over="ignore", invalid="ignore"):
        col = np.clip(np.floor((x - ox) / res), -big, big).astype(np.int64)
        row = np.clip(h - 1 - np.floor((y - oy) / res), -big, big).astype(np.int64)
    return row, col


def geotransform(resolution: float, origin, shape) -> tuple[float, float, float, float, float, float]:
    """The GDAL geotransform ``(a, b, c, d, e, f)`` of a north-up grid: pixel ``(col, row)``'s upper-left
    corner is at ``x = c + a * col``, ``y = f + e * row``, with ``a = resolution``, ``e = -resolution``
    and ``(c, f)`` the grid's upper-left corner, ``(ox, oy + H * resolution)``.

    Examples
    --------
    >>> geotransform(0.5, (10.0, 20.0, 0.0), (4, 6))
    (0.5, 0.0, 10.0, 0.0, -0.5, 22.0)
    """
    res = check_positive("resolution", resolution)
    ox, oy = check_origin(origin)
    return (res, 0.0, ox, 0.0, -res, oy + int(shape[0]) * res)


# --------------------------------------------------------------------------- cells and metres in messages
def cell_text(p) -> str:
    """A (row, col) cell or continuous cell position for messages, its axes named.

    >>> cell_text((3, 4)), cell_text((2.5, -0.25))
    ('(row 3, col 4)', '(row 2.5, col -0.25)')
    """
    return f"(row {float(p[0]):.6g}, col {float(p[1]):.6g})"


def rc_text(cell) -> str:
    """A grid cell for messages, its axes named (``--pixels`` takes column, row; cells are row, column).

    >>> rc_text((766, 744))
    'row 766, col 744'
    """
    return f"row {int(cell[0])}, col {int(cell[1])}"


def size_text(h: int, w: int) -> str:
    """A grid's size for messages, as `vinemap info` gives it: width x height."""
    return f"{w} x {h} cells (width x height)"


def metres_text(v) -> str:
    """A map-frame coordinate in metres to the millimetre, without trailing zeros (UTM northings need 7+ digits).

    >>> metres_text(4623570.25), metres_text(419600.0), metres_text(0.4), metres_text(-0.0005)
    ('4623570.25', '419600', '0.4', '-0.001')
    """
    v = float(v)
    if abs(v) >= 1e12:  # no coordinate of a map: short, not a 300-digit echo of 1e308
        return f"{v:.6g}"
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text
