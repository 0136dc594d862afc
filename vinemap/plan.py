"""Path planning on occupancy grids: grid A*, OMPL sampling planners and checks.

This module proves that a map is navigable.  It is pure: it takes an
``(H, W)`` int8 occupancy grid (values ``-1`` unknown, ``0`` free, ``100``
occupied, in image order: row 0 is the top of the map, the highest ``y``)
plus its resolution and origin, and returns arrays and dataclasses.  It never
reads files or prints.

Coordinates
-----------
* **Map frame** (metres): the cell ``(row, col)`` centre lies at
  ``x = ox + (col + 0.5) * resolution`` and
  ``y = oy + (H - row - 0.5) * resolution``, where ``(ox, oy)`` is the
  lower-left corner of the raster (the ROS ``origin``).  See
  :func:`cell_to_xy` and :func:`xy_to_cell`.
* **Continuous cell coordinates** ``(row, col)`` (floats): integer values are
  cell centres, and cell ``(r, c)`` covers ``r - 0.5 <= row < r + 0.5``,
  ``c - 0.5 <= col < c + 0.5``.  OMPL plans in these coordinates, and A* paths
  (integer cells) are valid continuous paths through cell centres.

Free space and connectivity
---------------------------
:func:`free_space` blocks occupied cells (and unknown ones unless
``unknown="free"``) and inflates them by the robot radius.  The A* graph is
8-connected without corner cutting: a diagonal step needs both orthogonal
neighbours free.  Two cells are therefore joined exactly when they are joined
by 4-connected steps, so the connected components of that graph are the
4-connected components of the free mask (:func:`free_components`).

OMPL edges are checked exactly and conservatively (:func:`segment_is_free`):
a straight motion is valid only if every cell whose *closed* square it touches
is free, so a motion cannot slip between two blocked cells that touch at a
corner, just as A* cannot.  :func:`validate_path` re-checks every returned
path by independent sampling.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .errors import NoPathError, UsageError

__all__ = [
    "astar_searcher",
    "PLANNERS",
    "OMPL_PLANNERS",
    "free_space",
    "free_components",
    "astar_path",
    "ompl_path",
    "OmplStats",
    "segment_is_free",
    "validate_path",
    "xy_to_cell",
    "cell_to_xy",
    "PlanResult",
    "plan",
    "PairCheck",
    "CheckReport",
    "check_navigability",
]

SQRT2 = math.sqrt(2.0)

#: OMPL planners that :func:`ompl_path` accepts (a closed set).
OMPL_PLANNERS = ("rrtconnect", "rrtstar", "bitstar", "prmstar")
#: Every planner name :func:`plan` accepts.
PLANNERS = ("astar",) + OMPL_PLANNERS

#: Relative tolerance on ``robot_radius / resolution`` so that, e.g., 0.3 m at
#: 0.1 m/cell blocks cells exactly 3 cells away despite 0.3 / 0.1 < 3 in floats.
_RADIUS_RTOL = 1e-9
#: Tolerance (in cells) for "this point lies on a cell boundary" in the exact
#: segment test; errs on the side of touching more cells.
_EDGE_TOL = 1e-9

# The 8 moves (drow, dcol, cost) in a fixed order: E, S, W, N, SE, SW, NW, NE.
_MOVES = ((0, 1, 1.0), (1, 0, 1.0), (0, -1, 1.0), (-1, 0, 1.0),
          (1, 1, SQRT2), (1, -1, SQRT2), (-1, -1, SQRT2), (-1, 1, SQRT2))


# --------------------------------------------------------------------------- #
# input checks
# --------------------------------------------------------------------------- #
def _check_grid(grid) -> np.ndarray:
    grid = np.asarray(grid)
    if grid.ndim != 2 or grid.size == 0:
        raise UsageError(f"grid must be a non-empty (H, W) array, not shape {grid.shape}.")
    if not np.issubdtype(grid.dtype, np.integer):
        raise UsageError(f"grid must hold integers (-1 unknown, 0 free, 100 occupied), not {grid.dtype}.")
    lo, hi = int(grid.min()), int(grid.max())
    if lo < -1 or hi > 100:
        bad = lo if lo < -1 else hi
        raise UsageError(f"grid value {bad} is outside -1..100 (-1 unknown, 0 free, 1..100 occupied).")
    return grid


def _check_free(free) -> np.ndarray:
    free = np.asarray(free)
    if free.ndim != 2 or free.size == 0:
        raise UsageError(f"free must be a non-empty (H, W) boolean array, not shape {free.shape}.")
    if free.dtype != bool:
        raise UsageError(f"free must be a boolean mask (True = traversable), not {free.dtype}; see free_space().")
    return free


def _check_positive(name: str, value, *, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise UsageError(f"{name} == {value!r}, must be a number.") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        op = ">=" if allow_zero else ">"
        raise UsageError(f"{name} == {value}, must be a finite number {op} 0.")
    return v


#: the longest OMPL time budget: OMPL's deadline (now + budget) overflows for budgets near 1e10 s
#: and then times out at once, so longer budgets are refused rather than silently broken
MAX_TIME_S = 86400.0


def _check_time(name: str, value) -> float:
    t = _check_positive(name, value)
    if t > MAX_TIME_S:
        raise UsageError(f"{name} == {t:g} s, must be <= {MAX_TIME_S:g} s (one day).")
    return t


def _check_unknown(unknown: str) -> str:
    if unknown not in ("obstacle", "free"):
        raise UsageError(f"unknown == {unknown!r}, must be one of 'obstacle', 'free'.")
    return unknown


def _check_origin(origin) -> tuple[float, float]:
    try:
        values = [float(v) for v in origin]
    except (TypeError, ValueError):
        raise UsageError(f"origin == {origin!r}, must be (x, y) or (x, y, yaw) in metres.") from None
    if len(values) not in (2, 3) or not all(math.isfinite(v) for v in values):
        raise UsageError(f"origin == {origin!r}, must be 2 or 3 finite numbers (x, y[, yaw]).")
    if len(values) == 3 and values[2] != 0.0:
        raise UsageError(f"origin yaw == {values[2]}, must be 0: rotated maps are not supported.")
    return values[0], values[1]


def _check_point(name: str, point, *, integer: bool) -> tuple:
    try:
        values = tuple(float(v) for v in point)
    except (TypeError, ValueError):
        raise UsageError(f"{name} == {point!r}, must be a pair of numbers.") from None
    if len(values) != 2 or not all(math.isfinite(v) for v in values):
        raise UsageError(f"{name} == {point!r}, must be 2 finite numbers.")
    if integer:
        if any(v != int(v) for v in values):
            raise UsageError(f"{name} == {point!r}, must be an integer (row, col) cell.")
        return int(values[0]), int(values[1])
    return values


def _cell(p) -> str:
    """A (row, col) cell or continuous cell position for messages, its axes named.

    >>> _cell((3, 4)), _cell((2.5, -0.25))
    ('(row 3, col 4)', '(row 2.5, col -0.25)')
    """
    return f"(row {float(p[0]):.6g}, col {float(p[1]):.6g})"


def _grid(h: int, w: int) -> str:
    """A grid's size for messages, as `vinemap info` gives it: width x height."""
    return f"{w} x {h} cells (width x height)"


def _check_endpoint(free: np.ndarray, name: str, cell: tuple[int, int]) -> None:
    h, w = free.shape
    r, c = cell
    if not (0 <= r < h and 0 <= c < w):
        raise NoPathError(f"{name} {_cell(cell)} is outside the grid of {_grid(h, w)}.")
    if not free[r, c]:
        raise NoPathError(f"{name} {_cell(cell)} is inside an obstacle.")


# --------------------------------------------------------------------------- #
# free space
# --------------------------------------------------------------------------- #
def free_space(grid, *, robot_radius: float = 0.0, resolution: float, unknown: str = "obstacle") -> np.ndarray:
    """Cells a disc robot of radius *robot_radius* may occupy.

    Obstacles are the occupied cells (values 1..100) and, unless
    ``unknown="free"``, the unknown cells (-1).  A cell is blocked when the
    Euclidean distance from its centre to the centre of the nearest obstacle
    cell is ``<= robot_radius / resolution`` cells (with a relative tolerance
    of 1e-9, so 0.3 m at 0.1 m/cell blocks cells exactly 3 cells away).  With
    ``robot_radius=0`` exactly the obstacle cells are blocked.  The map
    border is not an obstacle.

    Parameters
    ----------
    grid : (H, W) int array
        Occupancy grid, -1 unknown, 0 free, 1..100 occupied.
    robot_radius : float
        Robot radius in metres, ``>= 0``.
    resolution : float
        Cell size in metres per cell, ``> 0``.
    unknown : {'obstacle', 'free'}
        How to treat unknown cells.

    Returns
    -------
    free : (H, W) bool array
        True where the robot centre may be.

    Raises
    ------
    UsageError
        Negative or NaN radius, bad resolution, bad ``unknown`` or grid.

    Examples
    --------
    >>> g = np.zeros((5, 5), np.int8); g[2, 2] = 100
    >>> free_space(g, robot_radius=0.1, resolution=0.1).astype(int)
    array([[1, 1, 1, 1, 1],
           [1, 1, 0, 1, 1],
           [1, 0, 0, 0, 1],
           [1, 1, 0, 1, 1],
           [1, 1, 1, 1, 1]])
    """
    grid = _check_grid(grid)
    radius = _check_positive("robot_radius", robot_radius, allow_zero=True)
    res = _check_positive("resolution", resolution)
    obstacle = grid > 0
    if _check_unknown(unknown) == "obstacle":
        obstacle |= grid < 0
    if radius == 0.0 or not obstacle.any():
        return ~obstacle
    from scipy import ndimage

    dist = ndimage.distance_transform_edt(~obstacle)
    return dist > (radius / res) * (1.0 + _RADIUS_RTOL)


def free_components(free) -> tuple[np.ndarray, np.ndarray]:
    """Connected components of free space for 8-connected moves without corner cutting.

    Because a diagonal step needs both orthogonal neighbours free, these are
    the 4-connected components of *free*.

    Parameters
    ----------
    free : (H, W) bool array

    Returns
    -------
    labels : (H, W) int32 array
        0 for blocked cells, else the component id, numbered by decreasing
        size (1 = largest; ties broken by first cell in row-major order).
    sizes : (n,) int64 array
        ``sizes[k]`` is the number of cells of component ``k + 1``.

    Examples
    --------
    >>> f = np.array([[1, 0, 1], [0, 1, 1]], bool)
    >>> labels, sizes = free_components(f)
    >>> labels
    array([[2, 0, 1],
           [0, 1, 1]], dtype=int32)
    >>> sizes
    array([3, 1])
    """
    free = _check_free(free)
    from scipy import ndimage

    raw, n = ndimage.label(free, structure=[[0, 1, 0], [1, 1, 1], [0, 1, 0]])
    if n == 0:
        return raw.astype(np.int32), np.zeros(0, np.int64)
    counts = np.bincount(raw.ravel(), minlength=n + 1)[1:]
    order = np.argsort(-counts, kind="stable")  # label ids already follow row-major first cells
    remap = np.zeros(n + 1, np.int32)
    remap[order + 1] = np.arange(1, n + 1, dtype=np.int32)
    return remap[raw], counts[order].astype(np.int64)


# --------------------------------------------------------------------------- #
# grid A*
# --------------------------------------------------------------------------- #
_MOVE_TABLE_CACHE: dict[int, list] = {}


def _move_table(width: int) -> list:
    """For each 8-bit move mask, the tuple of (flat offset, is_diagonal) it allows."""
    table = _MOVE_TABLE_CACHE.get(width)
    if table is None:
        table = [tuple((dr * width + dc, int(bool(dr and dc))) for bit, (dr, dc, _) in enumerate(_MOVES)
                       if mask >> bit & 1)
                 for mask in range(256)]
        _MOVE_TABLE_CACHE.clear()
        _MOVE_TABLE_CACHE[width] = table
    return table


def _move_masks(free: np.ndarray) -> np.ndarray:
    """(H, W) uint8: bit k set when move ``_MOVES[k]`` from the cell is allowed."""
    h, w = free.shape
    pad = np.zeros((h + 2, w + 2), bool)
    pad[1:-1, 1:-1] = free

    def shifted(dr, dc):
        return pad[1 + dr:h + 1 + dr, 1 + dc:w + 1 + dc]

    masks = np.zeros((h, w), np.uint8)
    for bit, (dr, dc, _) in enumerate(_MOVES):
        ok = free & shifted(dr, dc)
        if dr and dc:  # no corner cutting: both orthogonal neighbours must be free
            ok &= shifted(dr, 0) & shifted(0, dc)
        masks |= ok.astype(np.uint8) << bit
    return masks


class _GridGraph:
    """The 8-connected, no-corner-cutting move graph of a free mask, for A* queries.

    Building it (move masks for every cell) costs a few vectorised passes;
    :meth:`search` reuses it across queries.

    Costs are exact integers: a straight step costs ``S = 2**k`` and a
    diagonal one ``D = round(sqrt(2) * S)``, with ``S > 1.5 * n**2`` for a
    grid of ``n`` cells.  Any two paths of at most ``n`` steps then compare
    in this integer model exactly as their true lengths ``a + b * sqrt(2)``
    compare, and equal lengths give equal integers, so real ties are ties
    and the result is optimal for the true costs.  The octile heuristic
    ``(dmax - dmin) * S + dmin * D`` is consistent for these costs.
    """

    def __init__(self, free: np.ndarray, *, compiled: bool = True):
        self.shape = free.shape
        h, w = free.shape
        n = self.n = h * w
        self.S = 1 << max(20, (3 * n * n // 2).bit_length() + 1)
        self.D = round(SQRT2 * self.S)
        self.mask_array = np.ascontiguousarray(_move_masks(free).ravel())
        self.compiled = compiled
        self._lists = None
        self._work = None

    def _python_tables(self):
        if self._lists is None:
            moves = [tuple((off, self.D if diag else self.S) for off, diag in entry)
                     for entry in _move_table(self.shape[1])]
            self._lists = (self.mask_array.tolist(), moves)
        return self._lists

    def heuristic(self, goal: tuple[int, int]) -> list:
        """Octile heuristic of every cell towards *goal*, as a flat list of ints."""
        h, w = self.shape
        S, D = self.S, self.D
        dr = np.abs(np.arange(h, dtype=np.int64) - goal[0])[:, None]
        dc = np.abs(np.arange(w, dtype=np.int64) - goal[1])[None, :]
        lo = np.minimum(dr, dc)
        if (h + w) * D < 2**62:  # int64 is exact
            return ((np.maximum(dr, dc) - lo) * S + lo * D).ravel().tolist()
        return [(max(a, b) - min(a, b)) * S + min(a, b) * D  # pragma: no cover - enormous grids
                for a in dr.ravel().tolist() for b in dc.ravel().tolist()]

    def search(self, start: tuple[int, int], goal: tuple[int, int]):
        """A* from *start* to *goal*; returns (flat path list or None, n_expanded).

        The compiled kernel (:mod:`vinemap._astar`) unless the graph was made
        with ``compiled=False``; both expand the same cells in the same order.
        """
        if self.compiled:
            from ._astar import compiled_search

            if self._work is None:
                from ._astar import Workspace

                self._work = Workspace(self.n)
            return compiled_search(self.mask_array, self.shape, start, goal, _MOVES, self._work)
        return self.search_python(start, goal)

    def search_python(self, start: tuple[int, int], goal: tuple[int, int]):
        """The plain-Python A* (the reference of the compiled one): integer costs ``S``/``D`` in a heapq."""
        h, w = self.shape
        n = self.n
        s = start[0] * w + start[1]
        t = goal[0] * w + goal[1]
        if s == t:
            return [s], 0
        masks, moves = self._python_tables()
        big = self.S * 4 * n  # larger than any path cost or heuristic
        hcost = self.heuristic(goal)
        g = [big] * n
        parent = [-1] * n
        closed = bytearray(n)
        g[s] = 0
        # Heap keys order by (f, h, index): ties in f prefer the node nearer
        # the goal, then the lower flat index, so the search is
        # deterministic.  They are packed into one int,
        # key = (f * big + h) * 2**ib + index, which heapq compares much
        # faster than tuples.
        ib = n.bit_length()
        imask = (1 << ib) - 1
        h0 = hcost[s]
        heap = [((h0 * big + h0) << ib) | s]
        pop, push = heapq.heappop, heapq.heappush
        expanded = 0
        found = False
        while heap:
            i = pop(heap) & imask
            if closed[i]:
                continue
            if i == t:
                found = True
                break
            closed[i] = 1
            expanded += 1
            gi = g[i]
            for off, cost in moves[masks[i]]:
                j = i + off
                ng = gi + cost
                if ng < g[j] and not closed[j]:
                    g[j] = ng
                    parent[j] = i
                    hj = hcost[j]
                    push(heap, (((ng + hj) * big + hj) << ib) | j)
        if not found:
            return None, expanded
        path = [t]
        while path[-1] != s:
            path.append(parent[path[-1]])
        path.reverse()
        return path, expanded


def _astar_search(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int], graph=None):
    """A* core on a checked mask; returns (flat path list or None, n_expanded)."""
    return (graph or _GridGraph(free)).search(start, goal)


def _grid_path_length(cells: np.ndarray) -> float:
    """Length of a path of 8-connected unit/diagonal steps, counted exactly."""
    if len(cells) < 2:
        return 0.0
    steps = np.abs(np.diff(cells, axis=0)).sum(axis=1)
    return float(np.count_nonzero(steps == 1) + SQRT2 * np.count_nonzero(steps == 2))


def astar_path(free, start, goal, *, return_stats: bool = False):
    """Shortest 8-connected grid path without corner cutting (A*).

    Straight steps cost 1, diagonal steps ``sqrt(2)``; a diagonal step needs
    both orthogonal neighbours free.  The heuristic is the octile distance
    (consistent, so the path is optimal).  Ties are broken deterministically:
    lower ``f``, then lower heuristic, then lower row-major index.  An
    unreachable goal is detected from the connected components
    (:func:`free_components`) before searching, so it costs milliseconds.

    Parameters
    ----------
    free : (H, W) bool array
        Traversable cells, e.g. from :func:`free_space`.
    start, goal : (row, col) int pairs
    return_stats : bool
        Also return the number of expanded cells.

    Returns
    -------
    path : (K, 2) int array
        ``(row, col)`` cells from start to goal inclusive.
    length : float
        Path length in cells.
    n_expanded : int
        Only with ``return_stats``: cells expanded by the search.

    Raises
    ------
    NoPathError
        Start or goal outside the grid or blocked, or goal unreachable.

    References
    ----------
    Hart, Nilsson & Raphael (1968), A formal basis for the heuristic
    determination of minimum cost paths. :DOI:`10.1109/TSSC.1968.300136`

    Examples
    --------
    >>> f = np.ones((3, 3), bool); f[1, 1] = False
    >>> path, length = astar_path(f, (0, 0), (2, 2))
    >>> path.tolist(), round(length, 3)
    ([[0, 0], [0, 1], [0, 2], [1, 2], [2, 2]], 4.0)
    """
    free = _check_free(free)
    start = _check_point("start", start, integer=True)
    goal = _check_point("goal", goal, integer=True)
    _check_endpoint(free, "start", start)
    _check_endpoint(free, "goal", goal)
    labels, _ = free_components(free)
    if labels[start] != labels[goal]:
        raise NoPathError(f"goal {_cell(goal)} not reachable from start {_cell(start)}: "
                          "they lie in different connected components of free space.")
    flat, expanded = _astar_search(free, start, goal)
    if flat is None:  # pragma: no cover - components said reachable
        raise NoPathError(f"goal {_cell(goal)} not reachable from start {_cell(start)}.")
    cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), free.shape[1])).astype(np.int64)
    length = _grid_path_length(cells)
    return (cells, length, expanded) if return_stats else (cells, length)


def astar_searcher(free):
    """A reusable :func:`astar_path` on one mask: ``search(start, goal) -> (cells, length)`` or None when there
    is no path (an end outside the grid or blocked, or the goal in another component).  The move graph and
    the connected components are built once, for any number of queries.

    Examples
    --------
    >>> f = np.ones((3, 3), bool); f[1, :2] = False
    >>> search = astar_searcher(f)
    >>> round(search((0, 0), (2, 0))[1], 3), search((0, 0), (1, 0))
    (6.0, None)
    """
    free = _check_free(free)
    labels, _ = free_components(free)
    graph = _GridGraph(free)
    H, W = free.shape

    def search(start, goal):
        (r0, c0), (r1, c1) = (int(v) for v in start), (int(v) for v in goal)
        if not (0 <= r0 < H and 0 <= c0 < W and 0 <= r1 < H and 0 <= c1 < W) or not (free[r0, c0] and free[r1, c1]) \
                or labels[r0, c0] != labels[r1, c1]:
            return None
        flat, _ = _astar_search(free, (r0, c0), (r1, c1), graph)
        if flat is None:  # pragma: no cover - components said reachable
            return None
        cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), W)).astype(np.int64)
        return cells, _grid_path_length(cells)

    return search


# --------------------------------------------------------------------------- #
# segment checks
# --------------------------------------------------------------------------- #
def segment_is_free(free, p0, p1) -> bool:
    """Exact, conservative test of a straight motion in continuous cell coordinates.

    True when both end points lie inside the grid and every cell whose closed
    square (``[r - 0.5, r + 0.5] x [c - 0.5, c + 0.5]``) the segment touches is
    free.  Touching a corner touches all four cells around it, so a segment
    never slips between two blocked cells that share only a corner.  A
    diagonal A* step passes exactly when both orthogonal neighbours are free.

    Parameters
    ----------
    free : (H, W) bool array
    p0, p1 : (row, col) float pairs

    Returns
    -------
    bool

    Examples
    --------
    >>> f = np.array([[1, 0], [0, 1]], bool)
    >>> segment_is_free(f, (0, 0), (1, 1))
    False
    >>> segment_is_free(np.ones((2, 2), bool), (0, 0), (1, 1))
    True
    """
    return _segment_is_free(np.asarray(free), float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]))


def _segment_is_free(free: np.ndarray, r0: float, c0: float, r1: float, c1: float) -> bool:
    h, w = free.shape
    # Shift so cell (r, c) is the square [r, r+1] x [c, c+1].
    u0 = np.array([r0 + 0.5, c0 + 0.5])
    d = np.array([r1 - r0, c1 - c0])
    ts = [np.array([0.0, 1.0])]
    for axis in (0, 1):
        if d[axis] != 0.0:
            a, b = sorted((u0[axis], u0[axis] + d[axis]))
            ks = np.arange(math.ceil(a), math.floor(b) + 1, dtype=float)
            ts.append((ks - u0[axis]) / d[axis])
    t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
    t = np.concatenate([t, 0.5 * (t[:-1] + t[1:])])
    pts = u0 + t[:, None] * d
    lim = np.array([h, w], float)
    if (pts < -_EDGE_TOL).any() or (pts > lim + _EDGE_TOL).any():
        return False
    near = np.rint(pts)
    on = np.abs(pts - near) <= _EDGE_TOL
    hi = np.where(on, near, np.floor(pts)).astype(np.int64)
    lo = np.where(on, near - 1, hi).astype(np.int64)
    top = np.array([h - 1, w - 1])
    lo = np.clip(lo, 0, top)
    hi = np.clip(hi, 0, top)
    return bool(free[lo[:, 0], lo[:, 1]].all() and free[lo[:, 0], hi[:, 1]].all()
                and free[hi[:, 0], lo[:, 1]].all() and free[hi[:, 0], hi[:, 1]].all())


def validate_path(free, path_cells, *, step: float = 0.5, exact: bool = False) -> None:
    """Check a path independently of the planner that made it.

    Every segment is sampled at spacing ``<= step`` cells (end points
    included); each sample must lie inside the grid and in a free cell (the
    cell containing continuous point ``p`` is ``floor(p + 0.5)``).  A
    diagonal step between free cells whose orthogonal neighbours are free
    passes (its midpoint, a cell corner, belongs to one of the four free
    cells).  Sampling can miss a sliver of a blocked cell thinner than
    about ``step / 2``; ``exact=True`` additionally applies the exact,
    conservative test of :func:`segment_is_free` to every segment.

    Parameters
    ----------
    free : (H, W) bool array
    path_cells : (K, 2) array
        ``(row, col)`` way points in continuous cell coordinates, ``K >= 1``.
    step : float
        Largest sample spacing in cells, ``> 0``.
    exact : bool
        Also run the exact segment test.

    Raises
    ------
    NoPathError
        Naming the first bad sample and its segment.
    UsageError
        Malformed *path_cells* or *step*.

    Examples
    --------
    >>> f = np.ones((3, 3), bool); f[1, 1] = False
    >>> validate_path(f, [(0, 0), (0, 2), (2, 2)])
    >>> validate_path(f, [(0, 0), (2, 2)])
    Traceback (most recent call last):
    ...
    vinemap.errors.NoPathError: path leaves free space at (row 0.666667, col 0.666667) (cell (row 1, col 1), blocked) on segment 0 from (row 0, col 0) to (row 2, col 2).
    """
    free = _check_free(free)
    step = _check_positive("step", step)
    pts = np.asarray(path_cells, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2 or len(pts) == 0:
        raise UsageError(f"path_cells must be a (K, 2) array with K >= 1, not shape {pts.shape}.")
    if not np.isfinite(pts).all():
        raise UsageError("path_cells holds NaN or infinite coordinates.")
    h, w = free.shape
    seg_len = np.hypot(*np.diff(pts, axis=0).T) if len(pts) > 1 else np.zeros(0)
    n = np.maximum(1, np.ceil(seg_len / step)).astype(np.int64)
    seg = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    samples = np.concatenate([pts[seg] + frac[:, None] * (pts[seg + 1] - pts[seg]), pts[-1:]])
    seg = np.concatenate([seg, [max(len(pts) - 2, 0)]])
    cells = np.floor(samples + 0.5).astype(np.int64)
    # A point on the far outer edge (row == H - 0.5) belongs to the last cell.
    inside = (samples >= -0.5).all(axis=1) & (samples[:, 0] <= h - 0.5) & (samples[:, 1] <= w - 0.5)
    cells = np.minimum(cells, [h - 1, w - 1])
    ok = inside.copy()
    ok[inside] = free[cells[inside, 0], cells[inside, 1]]
    if not ok.all():
        i = int(np.argmin(ok))
        k = int(seg[i])
        why = "blocked" if inside[i] else "outside the grid"
        p, a, b = (_cell(v) for v in (samples[i], pts[k], pts[min(k + 1, len(pts) - 1)]))
        raise NoPathError(f"path leaves free space at {p} (cell {_cell(cells[i])}, {why}) "
                          f"on segment {k} from {a} to {b}.")
    if exact:
        for k in range(len(pts) - 1):
            if not _segment_is_free(free, *pts[k], *pts[k + 1]):
                raise NoPathError(f"path segment {k} from {_cell(pts[k])} to {_cell(pts[k + 1])} "
                                  "touches a blocked cell.")


def _rc(cell) -> str:
    """A grid cell for messages, its axes named (``--pixels`` takes column, row; cells are row, column).

    >>> _rc((766, 744))
    'row 766, col 744'
    """
    return f"row {int(cell[0])}, col {int(cell[1])}"


def _m(v) -> str:
    """A map-frame coordinate in metres to the millimetre, without trailing zeros (UTM northings need 7+ digits).

    >>> _m(4623570.25), _m(419600.0), _m(0.4), _m(-0.0005)
    ('4623570.25', '419600', '0.4', '-0.001')
    """
    v = float(v)
    if abs(v) >= 1e12:  # no coordinate of a map: short, not a 300-digit echo of 1e308
        return f"{v:.6g}"
    text = f"{v:.3f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


# --------------------------------------------------------------------------- #
# OMPL
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class OmplStats:
    """What an OMPL run cost.

    Attributes
    ----------
    planner : str
    length_cells : float
        Length of the returned (simplified) path in cells.
    time_s : float
        Wall time of solve plus simplification.
    n_states : int or None
        Vertices in the planner's graph (tree or roadmap) after solving;
        None for BIT* (reading its planner data leaks it in OMPL's bindings).
    status : str
        OMPL's planner status.
    """

    planner: str
    length_cells: float
    time_s: float
    n_states: int | None
    status: str


def _ompl_seed(seed: int) -> int:
    # OMPL ignores seed 0; map any int onto 1 .. 2**31 - 1.
    return int(seed) % (2**31 - 1) + 1


def _make_planner(name: str, si):
    from ompl import geometric as og

    return {"rrtconnect": og.RRTConnect, "rrtstar": og.RRTstar,
            "bitstar": og.BITstar, "prmstar": og.PRMstar}[name](si)


def ompl_path(free, start, goal, *, planner: str = "rrtconnect", time_limit: float = 1.0,
              seed: int | None = None, simplify: bool = True, resolution: float = 1.0,
              cost_threshold: float | None = None):
    """Plan with an OMPL geometric planner in continuous cell coordinates.

    The state space is ``RealVectorStateSpace(2)`` over ``(row, col)`` with
    bounds ``[-0.5, H - 0.5] x [-0.5, W - 0.5]`` (the grid extent).  A state
    is valid when the cell containing it is free; motions are checked by a
    :class:`ompl.base.MotionValidator` that applies the exact, conservative
    :func:`segment_is_free` test (no fixed checking step at all, so no cell is
    skipped).  ``rrtconnect`` stops at its first exact solution.  The
    optimising planners (``rrtstar``, ``bitstar``, ``prmstar``) keep improving
    for the whole *time_limit* unless *cost_threshold* is given, in which case
    they stop at the first path at most that long.  Only exact solutions are
    returned; the path is then shortened with ``SimpleSetup.simplifySolution``
    (run to convergence, which keeps results repeatable for a fixed seed) and
    checked with :func:`validate_path`.

    Parameters
    ----------
    free : (H, W) bool array
    start, goal : (row, col) float pairs
        Continuous cell coordinates (integers are cell centres).
    planner : {'rrtconnect', 'rrtstar', 'bitstar', 'prmstar'}
    time_limit : float
        Planning time budget in seconds, ``> 0``.
    seed : int, optional
        Seed for ``ompl.util.RNG.setSeed`` (repeatable runs); None leaves
        OMPL's own seeding alone.
    simplify : bool
        Shorten the solution with the path simplifier.
    resolution : float
        Metres per cell, used only in error messages.
    cost_threshold : float, optional
        Path length in cells at which optimising planners may stop.

    Returns
    -------
    path : (K, 2) float array
        ``(row, col)`` way points from start to goal.
    stats : OmplStats

    Raises
    ------
    NoPathError
        Start or goal outside the grid or blocked, or no exact solution
        within the time limit (approximate solutions are not accepted).
    UsageError
        Unknown planner or bad numbers.

    References
    ----------
    Sucan, Moll & Kavraki (2012), The Open Motion Planning Library.
    :DOI:`10.1109/MRA.2012.2205651`
    """
    free = _check_free(free)
    if planner not in OMPL_PLANNERS:
        raise UsageError(f"planner == {planner!r}, must be one of {', '.join(map(repr, OMPL_PLANNERS))}.")
    time_limit = _check_time("time_limit", time_limit)
    res = _check_positive("resolution", resolution)
    if cost_threshold is not None:
        cost_threshold = _check_positive("cost_threshold", cost_threshold)
    start = _check_point("start", start, integer=False)
    goal = _check_point("goal", goal, integer=False)
    h, w = free.shape
    for name, p in (("start", start), ("goal", goal)):
        if not (-0.5 <= p[0] <= h - 0.5 and -0.5 <= p[1] <= w - 0.5):
            raise NoPathError(f"{name} {_cell(p)} is outside the grid of {_grid(h, w)}.")
        cell = (min(int(math.floor(p[0] + 0.5)), h - 1), min(int(math.floor(p[1] + 0.5)), w - 1))
        if not free[cell]:
            raise NoPathError(f"{name} {_cell(p)} (cell {_cell(cell)}) is inside an obstacle.")
    if start == goal:
        return np.array([start], float), OmplStats(planner, 0.0, 0.0, 0, "Exact solution")

    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    previous_level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        if seed is not None:
            ou.RNG.setSeed(_ompl_seed(seed))
        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, -0.5)
        bounds.setHigh(0, h - 0.5)
        bounds.setLow(1, -0.5)
        bounds.setHigh(1, w - 0.5)
        space.setBounds(bounds)
        ss = og.SimpleSetup(space)
        buf = np.ascontiguousarray(free).tobytes()
        hmax, wmax = h - 0.5, w - 0.5

        def is_valid(state) -> bool:
            r = state[0]
            c = state[1]
            if not (-0.5 <= r <= hmax and -0.5 <= c <= wmax):
                return False
            ri = min(int(r + 0.5), h - 1)
            ci = min(int(c + 0.5), w - 1)
            return buf[ri * w + ci] != 0

        class _ExactMotion(ob.MotionValidator):
            def checkMotion(self, s1, s2) -> bool:  # noqa: N802 - OMPL's name
                return _segment_is_free(free, s1[0], s1[1], s2[0], s2[1])

        ss.setStateValidityChecker(is_valid)
        si = ss.getSpaceInformation()
        motion = _ExactMotion(si)
        si.setMotionValidator(motion)
        objective = ob.PathLengthOptimizationObjective(si)
        if cost_threshold is not None:
            objective.setCostThreshold(ob.Cost(cost_threshold))
        ss.setOptimizationObjective(objective)
        s, g = space.allocState(), space.allocState()
        s[0], s[1] = start
        g[0], g[1] = goal
        ss.setStartAndGoalStates(s, g, 1e-9)
        ss.setPlanner(_make_planner(planner, si))
        ss.setup()
        t0 = time.perf_counter()
        status = ss.solve(time_limit)
        exact = ss.haveExactSolutionPath()
        if exact and simplify:
            ss.simplifySolution()
        elapsed = time.perf_counter() - t0
        n_states = None
        if planner != "bitstar":
            # BIT*'s planner data keeps its SpaceInformation alive for good (a reference cycle in OMPL's
            # bindings that nanobind lists as leaked at exit), so its vertex count is not reported
            pdata = ob.PlannerData(si)
            ss.getPlanner().getPlannerData(pdata)
            n_states = int(pdata.numVertices())
            del pdata
        status_text = status.asString()
        if not exact:
            raise NoPathError(f"{planner} found no exact path from {_cell(start)} to {_cell(goal)} "
                              f"(grid {_grid(h, w)} at {res:g} m/cell) within {time_limit:g} s "
                              f"(OMPL status: {status_text}).")
        sol = ss.getSolutionPath()
        path = np.array([(st[0], st[1]) for st in sol.getStates()], float)
    finally:
        ou.setLogLevel(previous_level)
    # The goal region has a 1e-9 tolerance: pin the end points exactly.
    path[0], path[-1] = start, goal
    validate_path(free, path)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    return path, OmplStats(planner, length, elapsed, n_states, status_text)


# --------------------------------------------------------------------------- #
# map frame
# --------------------------------------------------------------------------- #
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
    res = _check_positive("resolution", resolution)
    ox, oy = _check_origin(origin)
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
    res = _check_positive("resolution", resolution)
    ox, oy = _check_origin(origin)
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


# --------------------------------------------------------------------------- #
# one query
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class PlanResult:
    """One planned path.

    Attributes
    ----------
    planner : str
    path_xy : (K, 2) float array
        Way points ``(x, y)`` in map-frame metres.
    path_cells : (K, 2) array
        Way points ``(row, col)``: integer cells for A*, continuous cell
        coordinates for OMPL.
    length_m : float
        Path length in metres.
    time_s : float
        Planning time in seconds (search, or solve + simplification).
    n_states : int or None
        Cells A* expanded, or vertices in the OMPL planner graph (None for BIT*).
    """

    planner: str
    path_xy: np.ndarray = field(repr=False)
    path_cells: np.ndarray = field(repr=False)
    length_m: float
    time_s: float
    n_states: int | None


def _describe_blocked(grid, free, cell, *, radius, res, unknown) -> str:
    v = int(grid[cell])
    if v > 0:
        return "is inside an obstacle"
    if v < 0 and unknown == "obstacle":
        return "is in unknown space (plan through it with unknown='free', --unknown free)"
    return f"is inside an obstacle inflated by the robot radius {radius:g} m"


def plan(grid, start, goal, *, resolution: float, origin, robot_radius: float = 0.0,
         planner: str = "astar", unknown: str = "obstacle", seed: int | None = None,
         time_limit: float = 1.0, pixels: bool = False, free=None) -> PlanResult:
    """Plan a collision-free path between two map points.

    Start and goal are snapped to the centres of the cells containing them,
    so every planner answers the same query; the returned path is validated
    with :func:`validate_path` (a path that fails is an error, not a result).

    Parameters
    ----------
    grid : (H, W) int array
        Occupancy grid in image order (-1 unknown, 0 free, 100 occupied).
    start, goal : (x, y) float pairs
        Map-frame metres, or with ``pixels=True`` image pixel coordinates
        ``(u, v) = (col, row)`` counted from the top-left pixel (fractions
        are floored).
    resolution : float
        Metres per cell.
    origin : (x, y) or (x, y, 0)
        Lower-left corner of the raster in metres (the ROS ``origin``).
    robot_radius : float
        Metres; obstacles are inflated by it (:func:`free_space`).
    planner : {'astar', 'rrtconnect', 'rrtstar', 'bitstar', 'prmstar'}
    unknown : {'obstacle', 'free'}
    seed : int, optional
        OMPL seed (ignored by A*).
    time_limit : float
        OMPL time budget in seconds.
    pixels : bool
        Interpret *start* and *goal* as pixel coordinates.
    free : (H, W) bool array, optional
        Precomputed :func:`free_space` for the same grid and options.

    Returns
    -------
    PlanResult

    Raises
    ------
    NoPathError
        Start or goal outside the map or blocked (saying why), goal
        unreachable, or no OMPL solution in time.
    UsageError
        Bad planner name or numbers.

    Examples
    --------
    >>> g = np.zeros((3, 4), np.int8); g[:2, 1] = 100
    >>> r = plan(g, (0.05, 0.25), (0.35, 0.25), resolution=0.1, origin=(0, 0, 0))
    >>> r.path_cells.tolist(), round(r.length_m, 4)
    ([[0, 0], [1, 0], [2, 0], [2, 1], [2, 2], [1, 3], [0, 3]], 0.6414)
    """
    grid = _check_grid(grid)
    if planner not in PLANNERS:
        raise UsageError(f"planner == {planner!r}, must be one of {', '.join(map(repr, PLANNERS))}.")
    res = _check_positive("resolution", resolution)
    radius = _check_positive("robot_radius", robot_radius, allow_zero=True)
    _check_unknown(unknown)
    _check_origin(origin)
    h, w = grid.shape
    if free is None:
        free = free_space(grid, robot_radius=radius, resolution=res, unknown=unknown)
    else:
        free = _check_free(free)
        if free.shape != grid.shape:
            raise UsageError(f"free has shape {free.shape}, grid {grid.shape}.")
    cells = []
    for name, p in (("start", start), ("goal", goal)):
        p = _check_point(name, p, integer=False)
        if pixels:
            cell = (int(math.floor(p[1])), int(math.floor(p[0])))
            where = f"{name} pixel ({p[0]:g}, {p[1]:g})"
        else:
            rc = xy_to_cell(p[0], p[1], resolution=res, origin=origin, shape=grid.shape)
            cell = (int(rc[0]), int(rc[1]))
            where = f"{name} ({_m(p[0])}, {_m(p[1])}) m"
        if not (0 <= cell[0] < h and 0 <= cell[1] < w):
            x0, y0 = cell_to_xy(h - 0.5, -0.5, resolution=res, origin=origin, shape=grid.shape)
            extent = (f"columns 0..{w - 1}, rows 0..{h - 1}" if pixels else
                      f"x {_m(x0)}..{_m(float(x0) + w * res)} m, y {_m(y0)}..{_m(float(y0) + h * res)} m")
            raise NoPathError(f"{where} is outside the map ({extent}).")
        if not free[cell]:
            why = _describe_blocked(grid, free, cell, radius=radius, res=res, unknown=unknown)
            raise NoPathError(f"{where} ({_rc(cell)}) {why}.")
        cells.append((cell, where))
    (s, s_where), (g, g_where) = cells

    def unreachable_reason() -> str:
        labels, _ = free_components(free)
        if labels[s] != labels[g]:
            return (f"{g_where} is not reachable from {s_where}: they lie in different "
                    f"connected components of free space (robot radius {radius:g} m, unknown = {unknown})")
        return ""

    if planner == "astar":
        why = unreachable_reason()
        if why:
            raise NoPathError(why + ".")
        t0 = time.perf_counter()
        flat, n_states = _astar_search(free, s, g)
        elapsed = time.perf_counter() - t0
        path_cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), w)).astype(np.int64)
        length_cells = _grid_path_length(path_cells)
        validate_path(free, path_cells)
    else:
        why = unreachable_reason()  # known before planning: OMPL would spend its whole budget on it
        if why:
            raise NoPathError(f"{planner}: {why}.")
        path_cells, stats = ompl_path(free, s, g, planner=planner, time_limit=time_limit,
                                      seed=seed, resolution=res)
        elapsed, n_states, length_cells = stats.time_s, stats.n_states, stats.length_cells
    x, y = cell_to_xy(path_cells[:, 0], path_cells[:, 1], resolution=res, origin=origin, shape=grid.shape)
    return PlanResult(planner=planner, path_xy=np.column_stack([x, y]), path_cells=path_cells,
                      length_m=length_cells * res, time_s=elapsed,
                      n_states=None if n_states is None else int(n_states))


# --------------------------------------------------------------------------- #
# navigability check
# --------------------------------------------------------------------------- #
@dataclass(frozen=True)
class PairCheck:
    """One start/goal query of :func:`check_navigability`.

    Attributes
    ----------
    kind : {'connected', 'disconnected'}
        Both cells in the largest component, or in different components.
    start_cell, goal_cell : (row, col)
    length_m : dict
        Planner name -> path length in metres, or None when no path.
    time_s : dict
        Planner name -> planning time in seconds.
    ok : bool
    """

    kind: str
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]
    length_m: dict
    time_s: dict
    ok: bool


@dataclass
class CheckReport:
    """Result of :func:`check_navigability`.

    Attributes
    ----------
    shape : (H, W)
    resolution, robot_radius : float
    unknown : str
    free_share, occupied_share, unknown_share : float
        Fractions of the raw grid's cells.
    inflated_free_share : float
        Fraction of cells free after inflation.
    component_sizes : (n,) int array
        Sizes of the free-space components, largest first.
    pairs : list of PairCheck
    length_factor : float
    planners : tuple of str
    attempts : int
        Most OMPL runs per connected query.
    failures : list of str
        One line per failed requirement; empty when :attr:`ok`.
    """

    shape: tuple[int, int]
    resolution: float
    robot_radius: float
    unknown: str
    free_share: float
    occupied_share: float
    unknown_share: float
    inflated_free_share: float
    component_sizes: np.ndarray
    pairs: list
    length_factor: float
    planners: tuple
    attempts: int = 1
    failures: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when every requirement held."""
        return not self.failures

    def summary(self) -> str:
        """Multi-line human-readable report."""
        h, w = self.shape
        sizes = self.component_sizes
        n_free = int(sizes.sum())
        lines = [
            f"map: {w} x {h} cells (width x height) at {self.resolution:g} m/cell; robot radius {self.robot_radius:g} m; "
            f"unknown cells as {self.unknown}",
            f"cells: {100 * self.free_share:.1f}% free, {100 * self.occupied_share:.1f}% occupied, "
            f"{100 * self.unknown_share:.1f}% unknown; {100 * self.inflated_free_share:.1f}% free after inflation",
        ]
        if len(sizes):
            rest = ", ".join(str(int(s)) for s in sizes[1:6]) + (", ..." if len(sizes) > 6 else "")
            lines.append(f"free space: {len(sizes)} component(s) (8-connected, no corner cutting); largest "
                         f"{int(sizes[0])} cells ({100 * sizes[0] / n_free:.1f}% of free space)"
                         + (f"; others {rest}" if rest else ""))
        else:
            lines.append("free space: none")
        for kind, what in (("connected", "connected pairs (largest component)"),
                           ("disconnected", "disconnected pairs (different components)")):
            group = [p for p in self.pairs if p.kind == kind]
            if not group:
                continue
            n_ok = sum(p.ok for p in group)
            parts = []
            for name in self.planners:
                lengths = [p.length_m.get(name) for p in group if p.length_m.get(name) is not None]
                times = [p.time_s[name] for p in group if name in p.time_s]
                mean_t = 1000 * sum(times) / len(times) if times else 0.0
                if kind == "connected":
                    mean_l = sum(lengths) / len(lengths) if lengths else float("nan")
                    parts.append(f"{name} {len(lengths)}/{len(group)} found, mean {mean_l:.2f} m, {mean_t:.1f} ms")
                else:
                    parts.append(f"{name} {len(group) - len(lengths)}/{len(group)} no path, {mean_t:.1f} ms")
            lines.append(f"{what}: {n_ok}/{len(group)} ok; " + "; ".join(parts))
        if any(p.kind == "connected" for p in self.pairs) and len(self.planners) > 1:
            lines.append(f"length rule: each OMPL path (best of up to {self.attempts} run(s)) "
                         f"<= {self.length_factor:g} x the A* path")
        for f in self.failures:
            lines.append(f"FAIL: {f}")
        lines.append("result: " + ("OK" if self.ok else f"FAILED ({len(self.failures)} problem(s))"))
        return "\n".join(lines)


def check_navigability(grid, *, resolution: float, origin, robot_radius: float = 0.0, pairs: int = 10,
                       seed: int = 0, unknown: str = "obstacle", length_factor: float = 1.5,
                       planners: Sequence[str] = ("astar", "rrtconnect"), time_limit: float = 1.0,
                       attempts: int = 5, cross_pairs: int | None = None,
                       cross_time_limit: float = 0.1, progress=None) -> CheckReport:
    """Check that a robot can plan on a map, with A* and OMPL agreeing.

    1. Shares of free / occupied / unknown cells and the connected components
       of inflated free space (:func:`free_components`).
    2. *pairs* random start/goal cells (distinct, uniform) in the largest
       component.  A* must find a validated path.  Each OMPL planner must
       find a validated, simplified path no longer than ``length_factor``
       times the A* length; it gets up to *attempts* independently seeded
       runs of *time_limit* seconds each and the shortest path counts (runs
       stop as soon as one is short enough).
    3. When there is more than one component, *cross_pairs* (default
       *pairs*) queries from the largest component to a random other one:
       every planner must report no path.  A* searches from the other
       component's side (a genuine search, not a label lookup, which
       exhausts that component once; later queries into it reuse the
       result); OMPL gets
       one run of *cross_time_limit* seconds and must find no exact
       solution.

    Why ``length_factor = 1.5`` and retries: the optimal 8-connected path is
    at most ~8% longer than the Euclidean shortest path, and a simplified
    RRTConnect path is usually within a few percent of it *when it goes the
    same way round the obstacles*.  The simplifier cannot change sides,
    though: between vine rows a single RRTConnect run often goes round the
    far end of a row (measured on a synthetic 1000 x 1000 vineyard: ratios
    up to 1.45, and 3.8 in 1 run of 20).  The factor tolerates such detours
    while flagging a planner that wanders; the retries make a spurious
    failure unlikely while a map whose corridors only the grid search gets
    through still fails every run.

    Deterministic for a given *seed*: cells are drawn with
    ``numpy.random.default_rng(seed)`` and every OMPL run gets a seed drawn
    from the same generator (a fixed number per query, whatever the
    outcomes).  Time-budgeted optimising planners (``rrtstar``, ``bitstar``,
    ``prmstar``) are only as repeatable as the machine's speed.

    Parameters
    ----------
    grid : (H, W) int array
    resolution : float
        Metres per cell.
    origin : (x, y) or (x, y, 0)
    robot_radius : float
        Metres.
    pairs : int
        Connected queries, ``>= 0``.
    seed : int
    unknown : {'obstacle', 'free'}
    length_factor : float
        Largest allowed OMPL / A* length ratio, ``>= 1``.
    planners : sequence of str
        Must include ``'astar'`` (the reference length); the others are OMPL
        planner names.
    time_limit : float
        OMPL budget per run of a connected query, seconds.
    attempts : int
        Most OMPL runs per connected query and planner, ``>= 1``.
    cross_pairs : int, optional
        Disconnected queries (default: *pairs*).
    cross_time_limit : float
        OMPL budget per disconnected query, seconds.
    progress : callable, optional
        ``progress(done, total)`` after every query (pairs, then cross pairs).

    Returns
    -------
    CheckReport
        ``report.ok``, ``report.failures`` and ``report.summary()``.

    Raises
    ------
    UsageError
        Bad options.

    Examples
    --------
    >>> g = np.zeros((20, 20), np.int8); g[:, 10] = 100
    >>> report = check_navigability(g, resolution=0.1, origin=(0, 0, 0), pairs=2)
    >>> report.ok, report.component_sizes.tolist()
    (True, [200, 180])
    """
    grid = _check_grid(grid)
    res = _check_positive("resolution", resolution)
    radius = _check_positive("robot_radius", robot_radius, allow_zero=True)
    _check_unknown(unknown)
    _check_origin(origin)
    planners = tuple(planners)
    if "astar" not in planners:
        raise UsageError("planners must include 'astar' (the reference path length).")
    for p in planners:
        if p not in PLANNERS:
            raise UsageError(f"planner == {p!r}, must be one of {', '.join(map(repr, PLANNERS))}.")
    if len(set(planners)) != len(planners):
        raise UsageError(f"planners == {planners!r} lists a planner twice.")
    cross_pairs = pairs if cross_pairs is None else cross_pairs
    for name, v, lo in (("pairs", pairs, 0), ("cross_pairs", cross_pairs, 0), ("attempts", attempts, 1)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
            raise UsageError(f"{name} == {v!r}, must be an integer >= {lo}.")
    try:
        factor = float(length_factor)
    except (TypeError, ValueError):
        factor = math.nan
    if not (math.isfinite(factor) and factor >= 1):
        raise UsageError(f"length_factor == {length_factor!r}, must be a finite number >= 1.")
    time_limit = _check_time("time_limit", time_limit)
    cross_time_limit = _check_positive("cross_time_limit", cross_time_limit)

    free = free_space(grid, robot_radius=radius, resolution=res, unknown=unknown)
    labels, sizes = free_components(free)
    n = grid.size
    report = CheckReport(
        shape=grid.shape, resolution=res, robot_radius=radius, unknown=unknown,
        free_share=float(np.count_nonzero(grid == 0)) / n,
        occupied_share=float(np.count_nonzero(grid > 0)) / n,
        unknown_share=float(np.count_nonzero(grid < 0)) / n,
        inflated_free_share=float(np.count_nonzero(free)) / n,
        component_sizes=sizes, pairs=[], length_factor=factor, planners=planners,
        attempts=int(attempts))
    if len(sizes) == 0:
        report.failures.append("no free cell after inflation: the robot cannot be placed anywhere "
                               f"(robot radius {radius:g} m, unknown cells as {unknown}).")
        return report
    if sizes[0] < 2:  # whatever --pairs: a robot that cannot move has no map to plan on
        report.failures.append("the largest free-space component has a single cell: nowhere to go.")
        return report

    rng = np.random.default_rng(seed)
    ompl_names = [p for p in planners if p != "astar"]
    graph = _GridGraph(free)
    w = grid.shape[1]
    flat_labels = labels.ravel()
    largest = np.flatnonzero(flat_labels == 1)

    def cell(i) -> tuple[int, int]:
        return int(i) // w, int(i) % w

    def describe(kind: str, k: int, s, g) -> str:
        (xs, xg), (ys, yg) = cell_to_xy([s[0], g[0]], [s[1], g[1]], resolution=res, origin=origin,
                                        shape=grid.shape)
        return f"{kind} {k} from ({_m(xs)}, {_m(ys)}) m ({_rc(s)}) to ({_m(xg)}, {_m(yg)}) m ({_rc(g)})"

    n_queries = pairs + (cross_pairs if len(sizes) > 1 else 0)
    for k in range(pairs):
        a, b = rng.choice(largest, size=2, replace=False)
        s, g = cell(a), cell(b)
        seeds = rng.integers(0, 2**31 - 1, size=(len(ompl_names), attempts))
        where = describe("pair", k, s, g)
        lengths: dict = {}
        times: dict = {}
        ok = True
        t0 = time.perf_counter()
        flat, _ = graph.search(s, g)
        times["astar"] = time.perf_counter() - t0
        lengths["astar"] = None
        if flat is None:
            report.failures.append(f"{where}: astar found no path inside one connected component.")
            ok = False
        else:
            cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), w))
            try:
                validate_path(free, cells)
                lengths["astar"] = _grid_path_length(cells) * res
            except NoPathError as exc:  # pragma: no cover - A* paths are valid by construction
                report.failures.append(f"{where}: astar path failed validation: {exc}")
                ok = False
        ref = lengths["astar"]
        for m, name in enumerate(ompl_names):
            best, last_error, spent = None, None, 0.0
            for run in range(attempts):
                try:
                    _, stats = ompl_path(free, s, g, planner=name, time_limit=time_limit,
                                         seed=int(seeds[m, run]), resolution=res)
                except NoPathError as exc:
                    last_error = exc
                    spent += time_limit
                    continue
                spent += stats.time_s
                if best is None or stats.length_cells < best.length_cells:
                    best = stats
                if ref is None or best.length_cells * res <= factor * ref + 1e-9:
                    break
            times[name] = spent
            runs = f"{run + 1} run(s) of {time_limit:g} s"
            if best is None:
                lengths[name] = None
                report.failures.append(f"{where}: {name} found no path in {runs}: {last_error}")
                ok = False
                continue
            lengths[name] = best.length_cells * res
            if ref is not None and lengths[name] > factor * ref + 1e-9:
                report.failures.append(f"{where}: {name} path {lengths[name]:.3f} m (best of {runs}) is longer "
                                       f"than {factor:g} x the A* path {ref:.3f} m.")
                ok = False
        report.pairs.append(PairCheck("connected", s, g, lengths, times, ok))
        if progress is not None:
            progress(k + 1, n_queries)

    if len(sizes) > 1:
        flooded: set[int] = set()
        for k in range(cross_pairs):
            other = int(rng.integers(2, len(sizes) + 1))
            s = cell(rng.choice(largest))
            g = cell(rng.choice(np.flatnonzero(flat_labels == other)))
            seeds = rng.integers(0, 2**31 - 1, size=len(ompl_names))
            where = describe("cross pair", k, s, g) + f" in a component of {int(sizes[other - 1])} cells"
            lengths, times, ok = {}, {}, True
            if other in flooded:  # that component was searched exhaustively already
                flat, times["astar"] = None, 0.0
            else:
                t0 = time.perf_counter()
                flat, _ = graph.search(g, s)  # from the other component: floods only that one
                times["astar"] = time.perf_counter() - t0
                if flat is None:
                    flooded.add(other)
            lengths["astar"] = None
            if flat is not None:  # pragma: no cover - would be a bug in the components
                lengths["astar"] = _grid_path_length(np.column_stack(np.divmod(np.asarray(flat), w))) * res
                report.failures.append(f"{where}: astar found a path between different components.")
                ok = False
            for m, name in enumerate(ompl_names):
                try:
                    _, stats = ompl_path(free, s, g, planner=name, time_limit=cross_time_limit,
                                         seed=int(seeds[m]), resolution=res)
                except NoPathError:
                    lengths[name] = None
                    times[name] = cross_time_limit
                    continue
                lengths[name] = stats.length_cells * res
                times[name] = stats.time_s
                report.failures.append(f"{where}: {name} found a {lengths[name]:.3f} m path "
                                       "between different components.")
                ok = False
            report.pairs.append(PairCheck("disconnected", s, g, lengths, times, ok))
            if progress is not None:
                progress(pairs + k + 1, n_queries)
    return report
