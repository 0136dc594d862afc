"""Corridor passability: can a disc robot drive each corridor of a row map from its entry to its exit?

``vinemap check --rows`` and the route graph (:mod:`vinemap.routes`) use :func:`corridor_check`; the row
scores (:func:`vinemap.rows.score_rows`) use :func:`passable`.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import NoPathError, UsageError
from ..grid import xy_to_cell
from .search import astar_path, check_free, free_space

__all__ = ["passable", "corridor_check"]


def passable(free: np.ndarray, start: tuple[int, int], goal: tuple[int, int], length_cells: float,
             length_factor: float) -> tuple[bool, float | None]:
    """Whether grid A* on ``free`` joins two cells with a path at most ``length_factor * length_cells`` long.

    The search runs on the bounding box of the ellipse with foci at the two
    cells in which every such path lies, so the answer is exact and fast.
    Returns (passable, path length in cells or None).
    """
    H, W = free.shape
    limit = length_factor * length_cells
    (r0, c0), (r1, c1) = start, goal
    if not (0 <= r0 < H and 0 <= c0 < W and 0 <= r1 < H and 0 <= c1 < W):
        return False, None
    m = int(math.ceil(limit / 2)) + 2
    R0, C0 = max(0, min(r0, r1) - m), max(0, min(c0, c1) - m)
    R1, C1 = min(H, max(r0, r1) + m + 1), min(W, max(c0, c1) + m + 1)
    try:
        _, length = astar_path(free[R0:R1, C0:C1], (r0 - R0, c0 - C0), (r1 - R0, c1 - C0))
    except NoPathError:
        return False, None
    return length <= limit + 1e-9, float(length)


def corridor_check(grid: np.ndarray, corridors: list[dict], *, resolution: float, origin,
                   robot_radius: float = 0.3, length_factor: float = 1.15, unknown: str = "obstacle",
                   free=None) -> list[dict]:
    """Plan along every corridor, entry to exit, with a disc robot (``vinemap check --rows``).

    ``corridors`` are dicts with ``xy`` ((K, 2) map-frame points) and
    optional ``parcel``/``index``.  A corridor is passable when grid A* on
    the map inflated by ``robot_radius`` goes from its first point to its
    last with a path at most ``length_factor`` times the mid-line's length.
    A corridor is entered when both its ends lie in the largest connected
    free area of the inflated map (8-connected, as A* moves): a robot
    driving on the map's main free space can get into it from either end.
    ``free`` is the inflated map when the caller has it already
    (:func:`~vinemap.planning.search.free_space` of the same grid and options).
    Returns one dict per corridor: parcel, index, length_m, passable,
    entered, path_m and, when not passable, the reason (``entry_reason``
    when not entered).
    """
    import cv2

    res = float(resolution)
    if free is None:
        free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    else:
        free = check_free(free)
        if free.shape != np.shape(grid):
            raise UsageError(f"free has shape {free.shape}, grid {np.shape(grid)}.")
    n_lab, labels, stats, _ = cv2.connectedComponentsWithStats(free.astype(np.uint8), connectivity=8,
                                                               ltype=cv2.CV_32S)
    main = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if n_lab > 1 else -1
    searched: dict = {}  # the same ends and limit: one search (a file may repeat a corridor many times)
    return [_corridor_entry(free, labels, main, c, res, origin, length_factor, searched) for c in corridors]


def _corridor_entry(free, labels, main: int, c: dict, res: float, origin, length_factor: float,
                    searched: dict) -> dict:
    """One corridor's result dict of :func:`corridor_check`."""
    H, W = free.shape
    xy = np.asarray(c["xy"], float)
    length_m = float(np.hypot(*np.diff(xy, axis=0).T).sum())
    rr, cc = xy_to_cell(xy[[0, -1], 0], xy[[0, -1], 1], resolution=res, origin=origin, shape=free.shape)
    entry = {"parcel": c.get("parcel"), "index": c.get("index"), "length_m": round(length_m, 2)}
    inside = [(0 <= r < H and 0 <= q < W) for r, q in zip(rr, cc)]
    ends_main = [bool(ok and labels[r, q] == main) for ok, r, q in zip(inside, rr, cc)]
    entry["entered"] = all(ends_main)
    if not entry["entered"]:
        entry["entry_reason"] = ("an end lies outside the map" if not all(inside) else
                                 "neither end is" if not any(ends_main) else "one end is")
        if all(inside):
            entry["entry_reason"] += " reachable from the map's largest free area"
    if not all(inside):
        entry.update(passable=False, path_m=None, reason="an end lies outside the map")
    elif not free[rr[0], cc[0]] or not free[rr[1], cc[1]]:
        entry.update(passable=False, path_m=None, reason="an end is blocked (within the robot radius of an obstacle)")
    else:
        key = (int(rr[0]), int(cc[0]), int(rr[1]), int(cc[1]), length_m)
        if key not in searched:
            searched[key] = passable(free, key[:2], key[2:4], length_m / res, length_factor)
        ok, plen = searched[key]
        entry.update(passable=ok, path_m=None if plen is None else round(plen * res, 2))
        if not ok:
            entry["reason"] = ("no path" if plen is None
                               else f"path {plen * res:.1f} m > {length_factor:g} x {length_m:.1f} m")
    return entry
