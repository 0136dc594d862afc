"""The map as the coverage planner sees it: inflated once, with its point checks, grid searches and the way
the robot drives each corridor (map-frame metres in, map-frame metres out)."""

from __future__ import annotations

import math

import numpy as np

from ..grid import cell_to_xy
from ..planning.search import astar_searcher, free_components, free_space, segment_is_free
from ._field import DistanceField
from .model import off_line, point_at, polyline_length, resample

__all__ = ["MapSpace", "STEP_CELLS", "drive_line", "end_pose", "runout"]

#: sample spacing of curves and checks, in cells (validate_path's default step is 0.5)
STEP_CELLS = 0.4
#: cells: points this close to a cell boundary count as on both sides of it (the files round to 2^-10 m)
SNAP = 0.01


class MapSpace:
    """The inflated map, with the checks and searches the planner needs."""

    def __init__(self, grid, *, resolution, origin, robot_radius, unknown):
        self.res = float(resolution)
        self.ox, self.oy = float(origin[0]), float(origin[1])
        self.free = free_space(grid, robot_radius=robot_radius, resolution=self.res, unknown=unknown)
        self.H, self.W = self.free.shape
        self.labels, _ = free_components(self.free)
        self._search = None
        self._fields: dict = {}

    # ----------------------------------------------------------------- coordinates and checks
    def rc(self, xy) -> np.ndarray:
        """Map-frame points -> continuous (row, col) cell coordinates."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([self.H - (xy[:, 1] - self.oy) / self.res - 0.5, (xy[:, 0] - self.ox) / self.res - 0.5],
                        axis=1)

    def cell(self, xy) -> tuple[int, int]:
        r, c = np.floor(self.rc(xy)[0] + 0.5).astype(int)
        return int(r), int(c)

    def inside(self, xy) -> bool:
        r, c = self.cell(xy)
        return 0 <= r < self.H and 0 <= c < self.W

    def label(self, xy) -> int:
        r, c = self.cell(xy)
        return int(self.labels[r, c]) if 0 <= r < self.H and 0 <= c < self.W else 0

    def xy(self, cells) -> np.ndarray:
        cells = np.asarray(cells)
        x, y = cell_to_xy(cells[:, 0], cells[:, 1], resolution=self.res, origin=(self.ox, self.oy),
                          shape=(self.H, self.W))
        return np.stack([x, y], axis=1)

    def free_at(self, xy) -> np.ndarray:
        """Whether each map-frame point lies on a free cell (False outside the map); a point within SNAP cells
        of a cell boundary must be free on both sides (the files round coordinates to 2^-10 m)."""
        rc = self.rc(xy)
        ok = (rc[:, 0] >= -0.5 + SNAP) & (rc[:, 1] >= -0.5 + SNAP) & (rc[:, 0] <= self.H - 0.5 - SNAP) \
            & (rc[:, 1] <= self.W - 0.5 - SNAP)
        lo = np.zeros(2, np.int64)
        hi = np.array([self.H - 1, self.W - 1])
        for dr in (-SNAP, SNAP):
            for dc in (-SNAP, SNAP):
                cells = np.minimum(np.maximum(np.floor(rc + (dr + 0.5, dc + 0.5)).astype(np.int64), lo), hi)
                ok &= self.free[cells[:, 0], cells[:, 1]]
        return ok

    def free_along(self, xy) -> bool:
        """Every sample of the polyline (every STEP_CELLS / 2 cells) on a free cell (see free_at)."""
        return bool(self.free_at(resample(np.asarray(xy, float), 0.5 * STEP_CELLS * self.res)).all())

    def segments_free(self, xy) -> bool:
        rc = self.rc(xy)
        return all(segment_is_free(self.free, tuple(a), tuple(b)) for a, b in zip(rc[:-1], rc[1:]))

    # ----------------------------------------------------------------- searches
    def field(self, xy, limit_m: float) -> DistanceField:
        """The grid distances from the cell of ``xy`` up to ``limit_m`` metres (cached per cell and limit)."""
        key = (self.cell(xy), round(limit_m, 3))
        if key not in self._fields:
            self._fields[key] = DistanceField(self.free, key[0], limit_m / self.res)
        return self._fields[key]

    def exact(self, xy) -> bool:
        """Every segment of the polyline free (the exact test ``vinemap check --route`` applies)."""
        from ..errors import NoPathError
        from ..planning.search import validate_path

        rc = self.rc(xy)
        try:
            validate_path(self.free, rc if len(rc) > 1 else np.concatenate([rc, rc]))
        except NoPathError:
            return False
        return True

    def polyline(self, cells: np.ndarray, p, q, thin: bool = True) -> np.ndarray:
        """A grid path as a map-frame polyline from point p to point q: thinned to the corners where the thinned
        line stays free (exactly), the exact end points added."""
        import cv2

        if len(cells) > 2 and thin:
            pts = cv2.approxPolyDP(cells[:, ::-1].astype(np.int32).reshape(-1, 1, 2), 0.5, False)[:, 0, ::-1]
            if self.segments_free(self.xy(pts)):
                cells = pts
        line = np.concatenate([np.asarray(p, float)[None, :2], self.xy(cells), np.asarray(q, float)[None, :2]])
        keep = np.concatenate([[True], np.hypot(*np.diff(line, axis=0).T) > 1e-9])
        return line[keep]

    def astar(self, p, q, thin: bool = True):
        """A* polyline (map frame, see :meth:`polyline`) from point p to point q, or None."""
        a, b = np.array(self.cell(p)), np.array(self.cell(q))
        margin = int(max(10.0, 0.5 * float(np.hypot(*(np.asarray(p[:2]) - q[:2])))) / self.res)
        lo = np.maximum(np.minimum(a, b) - margin, 0)
        hi = np.minimum(np.maximum(a, b) + margin + 1, (self.H, self.W))
        found = None
        if (hi - lo).prod() < 0.25 * self.H * self.W:  # a window round the two first: most transfers are local
            found = astar_searcher(self.free[lo[0]:hi[0], lo[1]:hi[1]])(a - lo, b - lo)
            if found is not None:
                found = (found[0] + lo, found[1])
        if found is None:
            if self._search is None:
                self._search = astar_searcher(self.free)
            found = self._search(a, b)
        return None if found is None else self.polyline(found[0], p, q, thin)

    def path(self, p, q, field: DistanceField | None = None, thin: bool = True):
        """A shortest grid path from point p to point q as a polyline: from ``field`` (a distance field from
        p's cell) where it reaches q, else by A*; None where the map has none.  Unthinned, its segments join
        8-neighbour cell centres of free cells, which no exact test fails."""
        if field is not None and field.source == self.cell(p):
            cells = field.path(self.cell(q))
            if cells is not None:
                return self.polyline(cells, p, q, thin)
        if not thin:
            field = self.field(p, 4.0 * float(np.hypot(*(np.asarray(p[:2]) - q[:2]))) + 10.0)
            cells = field.path(self.cell(q))
            if cells is not None:
                return self.polyline(cells, p, q, thin=False)
        return self.astar(p, q, thin)  # beyond the field's reach (or no field): A* over the whole map


# --------------------------------------------------------------------------- corridors
def drive_line(m: MapSpace, xy: np.ndarray, tolerance: float):
    """How the robot drives a corridor: its mid-line where free, else an A* path within ``tolerance`` of it
    (ends the mid-line's); (line, None) or (None, reason)."""
    import cv2

    rc = m.rc(xy)
    ends = [m.cell(xy[0]), m.cell(xy[-1])]
    for r, c in ends:
        if not (0 <= r < m.H and 0 <= c < m.W):
            return None, "an end lies outside the map"
        if not m.free[r, c]:
            return None, "an end is blocked (within the robot radius of an obstacle)"
    if m.segments_free(xy):
        return xy, None
    pad = int(math.ceil(tolerance / m.res)) + 2
    r0, c0 = np.maximum(np.floor(rc.min(0)).astype(int) - pad, 0)
    r1, c1 = np.minimum(np.ceil(rc.max(0)).astype(int) + pad + 1, (m.H, m.W))
    band = np.zeros((r1 - r0, c1 - c0), np.uint8)
    cv2.polylines(band, [np.round((rc - (r0, c0))[:, ::-1] * 16).astype(np.int32)], False, 1,
                  thickness=max(1, int(2 * tolerance / m.res)), lineType=cv2.LINE_8, shift=4)
    local = m.free[r0:r1, c0:c1] & band.astype(bool)
    found = astar_searcher(local)(np.array(ends[0]) - (r0, c0), np.array(ends[1]) - (r0, c0))
    reason = f"no way for the robot within {tolerance:g} m of its mid-line"
    if found is None:
        return None, reason
    line = np.concatenate([xy[:1], m.xy(found[0] + (r0, c0)), xy[-1:]])
    if off_line(line, xy) > tolerance or off_line(xy, line) > tolerance or not m.free_along(line):
        return None, reason
    return line, None


def end_pose(line: np.ndarray, at_end: bool, chord: float = 2.0):
    """Pose at an end of a drive line: its position, heading along the line over the last ``chord`` metres
    (outwards at the end, inwards at the start)."""
    L = polyline_length(line)
    if at_end:
        a, b = point_at(line, L - min(chord, L)), line[-1]
    else:
        a, b = line[0], point_at(line, min(chord, L))
    p = line[-1] if at_end else line[0]
    return np.array([p[0], p[1], math.atan2(b[1] - a[1], b[0] - a[0])])


def runout(m: MapSpace, pose, R: float, limit: float = 10.0, step: float = 0.25) -> tuple[float, float]:
    """How far the robot drives straight on out of a corridor end before it turns: (clear, longest).

    ``longest``: the straight run-out from the pose along its heading that stays free (up to ``limit``
    metres); ``clear``: the first distance where the cross-section ``R`` either side is free too (the robot is
    out of the rows and can swing either way), else ``longest``."""
    d = np.array([math.cos(pose[2]), math.sin(pose[2])])
    perp = np.array([-d[1], d[0]])
    p0 = np.asarray(pose[:2], float)
    fine = STEP_CELLS * m.res
    ray = p0 + np.arange(0.0, limit + 1e-9, fine)[:, None] * d
    ok = m.free_at(ray)
    longest = (np.argmin(ok) if not ok.all() else len(ok)) - 1
    if longest < 0:
        return 0.0, 0.0
    longest_m = math.floor(longest * fine / step) * step
    # the samples may pass a blocked cell's corner between them: transfers start from the run-out's end (its
    # cell must be free) and the route's check is exact, so the run-out must pass the exact segment test
    while longest_m > 0 and not m.segments_free(np.stack([p0, p0 + longest_m * d])):
        longest_m -= step
    if longest_m <= 0:
        return 0.0, 0.0
    es = np.arange(0.0, longest_m + 1e-9, step)
    ts = np.linspace(-R, R, max(3, int(math.ceil(2 * R / fine)) + 1))
    pts = p0 + es[:, None, None] * d + ts[None, :, None] * perp
    clear = m.free_at(pts.reshape(-1, 2)).reshape(len(es), len(ts)).all(axis=1)
    if clear.any():
        return float(es[int(np.argmax(clear))]), float(longest_m)
    return float(longest_m), float(longest_m)
