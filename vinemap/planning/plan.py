"""One query: :func:`plan` snaps two map points to cells and plans between them with A* or OMPL."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import NoPathError, UsageError
from ..grid import cell_to_xy, check_grid, check_origin, check_positive, metres_text, rc_text, xy_to_cell
from .ompl import OMPL_PLANNERS, ompl_path
from .search import astar_search, check_free, check_point, check_unknown, free_components, free_space, \
    grid_path_length, validate_path

__all__ = ["PLANNERS", "PlanResult", "plan"]

#: Every planner name :func:`plan` accepts.
PLANNERS = ("astar",) + OMPL_PLANNERS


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


def _query_cell(grid, free, name: str, p, *, res, origin, radius, unknown, pixels) -> tuple:
    """``((row, col), where)``: the cell of a query point and how messages name the point; NoPathError when
    it lies outside the map or on a blocked cell (saying why)."""
    h, w = grid.shape
    p = check_point(name, p, integer=False)
    if pixels:
        cell = (int(math.floor(p[1])), int(math.floor(p[0])))
        where = f"{name} pixel ({p[0]:g}, {p[1]:g})"
    else:
        rc = xy_to_cell(p[0], p[1], resolution=res, origin=origin, shape=grid.shape)
        cell = (int(rc[0]), int(rc[1]))
        where = f"{name} ({metres_text(p[0])}, {metres_text(p[1])}) m"
    if not (0 <= cell[0] < h and 0 <= cell[1] < w):
        x0, y0 = cell_to_xy(h - 0.5, -0.5, resolution=res, origin=origin, shape=grid.shape)
        extent = (f"columns 0..{w - 1}, rows 0..{h - 1}" if pixels else
                  f"x {metres_text(x0)}..{metres_text(float(x0) + w * res)} m, "
                  f"y {metres_text(y0)}..{metres_text(float(y0) + h * res)} m")
        raise NoPathError(f"{where} is outside the map ({extent}).")
    if not free[cell]:
        why = _describe_blocked(grid, free, cell, radius=radius, res=res, unknown=unknown)
        raise NoPathError(f"{where} ({rc_text(cell)}) {why}.")
    return cell, where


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
    grid = check_grid(grid, trinary=False)
    if planner not in PLANNERS:
        raise UsageError(f"planner == {planner!r}, must be one of {', '.join(map(repr, PLANNERS))}.")
    res = check_positive("resolution", resolution)
    radius = check_positive("robot_radius", robot_radius, allow_zero=True)
    check_unknown(unknown)
    check_origin(origin)
    h, w = grid.shape
    if free is None:
        free = free_space(grid, robot_radius=radius, resolution=res, unknown=unknown)
    else:
        free = check_free(free)
        if free.shape != grid.shape:
            raise UsageError(f"free has shape {free.shape}, grid {grid.shape}.")
    cells = [_query_cell(grid, free, name, p, res=res, origin=origin, radius=radius, unknown=unknown, pixels=pixels)
             for name, p in (("start", start), ("goal", goal))]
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
        flat, n_states = astar_search(free, s, g)
        elapsed = time.perf_counter() - t0
        path_cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), w)).astype(np.int64)
        length_cells = grid_path_length(path_cells)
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
