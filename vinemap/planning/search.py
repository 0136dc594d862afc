"""Free space and the grid search: inflation, components, A*, exact segment tests, path validation.

The base of :mod:`vinemap.planning`.  It is pure: it takes an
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
  :func:`vinemap.grid.cell_to_xy` and :func:`vinemap.grid.xy_to_cell`.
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

import numpy as np

from ..errors import NoPathError, UsageError
from ..grid import cell_text, check_grid, check_positive, size_text

__all__ = ["free_space", "free_components", "astar_path", "astar_searcher", "segment_is_free", "validate_path",
           "GridGraph"]

SQRT2 = math.sqrt(2.0)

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
def check_free(free) -> np.ndarray:
    """*free* as a non-empty (H, W) boolean array, else a UsageError."""
    free = np.asarray(free)
    if free.ndim != 2 or free.size == 0:
        raise UsageError(f"free must be a non-empty (H, W) boolean array, not shape {free.shape}.")
    if free.dtype != bool:
        raise UsageError(f"free must be a boolean mask (True = traversable), not {free.dtype}; see free_space().")
    return free


def check_unknown(unknown: str) -> str:
    """*unknown* when it is 'obstacle' or 'free', else a UsageError."""
    if unknown not in ("obstacle", "free"):
        raise UsageError(f"unknown == {unknown!r}, must be one of 'obstacle', 'free'.")
    return unknown


def check_point(name: str, point, *, integer: bool) -> tuple:
    """A pair of finite floats (ints with *integer*), else a UsageError naming it."""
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


def check_endpoint(free: np.ndarray, name: str, cell: tuple[int, int]) -> None:
    """NoPathError unless *cell* lies inside the grid on a free cell."""
    h, w = free.shape
    r, c = cell
    if not (0 <= r < h and 0 <= c < w):
        raise NoPathError(f"{name} {cell_text(cell)} is outside the grid of {size_text(h, w)}.")
    if not free[r, c]:
        raise NoPathError(f"{name} {cell_text(cell)} is inside an obstacle.")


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
    grid = check_grid(grid, trinary=False)
    radius = check_positive("robot_radius", robot_radius, allow_zero=True)
    res = check_positive("resolution", resolution)
    obstacle = grid > 0
    if check_unknown(unknown) == "obstacle":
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
    free = check_free(free)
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


class GridGraph:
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
            from .._astar import compiled_search

            if self._work is None:
                from .._astar import Workspace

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


def astar_search(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int], graph=None):
    """A* core on a checked mask; returns (flat path list or None, n_expanded)."""
    return (graph or GridGraph(free)).search(start, goal)


def grid_path_length(cells: np.ndarray) -> float:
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
    free = check_free(free)
    start = check_point("start", start, integer=True)
    goal = check_point("goal", goal, integer=True)
    check_endpoint(free, "start", start)
    check_endpoint(free, "goal", goal)
    labels, _ = free_components(free)
    if labels[start] != labels[goal]:
        raise NoPathError(f"goal {cell_text(goal)} not reachable from start {cell_text(start)}: "
                          "they lie in different connected components of free space.")
    flat, expanded = astar_search(free, start, goal)
    if flat is None:  # pragma: no cover - components said reachable
        raise NoPathError(f"goal {cell_text(goal)} not reachable from start {cell_text(start)}.")
    cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), free.shape[1])).astype(np.int64)
    length = grid_path_length(cells)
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
    free = check_free(free)
    labels, _ = free_components(free)
    graph = GridGraph(free)
    H, W = free.shape

    def search(start, goal):
        (r0, c0), (r1, c1) = (int(v) for v in start), (int(v) for v in goal)
        if not (0 <= r0 < H and 0 <= c0 < W and 0 <= r1 < H and 0 <= c1 < W) or not (free[r0, c0] and free[r1, c1]) \
                or labels[r0, c0] != labels[r1, c1]:
            return None
        flat, _ = astar_search(free, (r0, c0), (r1, c1), graph)
        if flat is None:  # pragma: no cover - components said reachable
            return None
        cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), W)).astype(np.int64)
        return cells, grid_path_length(cells)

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
    return segment_free(np.asarray(free), float(p0[0]), float(p0[1]), float(p1[0]), float(p1[1]))


def segment_free(free: np.ndarray, r0: float, c0: float, r1: float, c1: float) -> bool:
    """:func:`segment_is_free` on a checked mask and four floats (the OMPL motion validator's call)."""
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
    free = check_free(free)
    step = check_positive("step", step)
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
        p, a, b = (cell_text(v) for v in (samples[i], pts[k], pts[min(k + 1, len(pts) - 1)]))
        raise NoPathError(f"path leaves free space at {p} (cell {cell_text(cells[i])}, {why}) "
                          f"on segment {k} from {a} to {b}.")
    if exact:
        for k in range(len(pts) - 1):
            if not segment_free(free, *pts[k], *pts[k + 1]):
                raise NoPathError(f"path segment {k} from {cell_text(pts[k])} to {cell_text(pts[k + 1])} "
                                  "touches a blocked cell.")
