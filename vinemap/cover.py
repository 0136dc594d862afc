"""Coverage plans of a row map: drive every corridor once (``vinemap cover``).

A vineyard robot mows, sprays or scouts every inter-row and turns in the
headlands.  :func:`coverage_plan` orders the corridors of a row file and joins
them into one route a robot of ``robot_radius`` with a minimum turning radius
``turn_radius`` can drive on the map:

* **Corridor legs** follow each corridor's mid-line, or where a vine leans
  within the robot radius of it, a grid A* path that keeps within
  ``corridor_tolerance`` of it (else the corridor is left out, with the reason).
* **Turn legs** join the end of one corridor to the start of the next with a
  Dubins curve (forward only; ``turns="dubins"``) or a Reeds–Shepp curve (with
  reversing, the k-turn of a tractor; ``turns="reeds-shepp"``) of radius
  ``turn_radius``, from OMPL's ``DubinsStateSpace`` / ``ReedsSheppStateSpace``,
  interpolated every few centimetres and checked on the map inflated by the
  robot radius.  Where the turning radius exceeds half the row spacing a
  forward U-turn into the next corridor needs a wide loop, which the headland
  often has no room for: the order then skips corridors (Fields2Cover's
  skip / alternating pattern), because the costs say so.
* **Transfer legs**, where no curve is free: a grid A* path on the inflated map
  with a curve at each end onto and off it (``sharp`` where no curve fits: the
  heading jumps there; such transfers are priced ``SHARP_PENALTY_TURNS``
  U-turns extra, so they are the last resort).  Parcels are joined by transfers.

The order: corridors are grouped per parcel (and free area of the map); within
a group the order and the direction of each corridor solve a small asymmetric
travelling-salesman problem over corridor ends (exact dynamic programming for up to
``EXACT_MAX`` corridors, else greedy + 2-opt with segment reversal + or-opt), with costs
evaluated lazily: curve lengths first, replaced by the true cost (the
transfer, where the curve is blocked) of every transition the tour uses until
the tour uses only true costs.  Groups are chained greedily from the start.

References
----------
Dubins (1957), On curves of minimal length with a constraint on average curvature.
:DOI:`10.2307/2372560`.  Reeds & Shepp (1990), Optimal paths for a car that goes both forwards and
backwards. :DOI:`10.2140/pjm.1990.145.367`.  Mier, Valente & de Bruin (2023), Fields2Cover: an open-source
coverage path planning library for unmanned agricultural vehicles. :DOI:`10.1109/LRA.2023.3248439`.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, field

import numpy as np

from .errors import NoPathError, UsageError

__all__ = ["CoverageLeg", "CoveragePlan", "coverage_plan", "coverage_feature_collection", "coverage_csv",
           "nav2_waypoints", "check_coverage_route", "TURN_MODELS", "LEG_KINDS"]

#: the curve models of the headland turns (a closed set)
TURN_MODELS = ("dubins", "reeds-shepp")
#: the kinds of leg of a coverage route
LEG_KINDS = ("corridor", "turn", "transfer")
#: groups of at most this many corridors are ordered exactly (dynamic programming)
EXACT_MAX = 9
#: a transfer with a heading jump (no curve onto or off its A* path) costs this many extra U-turns (pi R each)
SHARP_PENALTY_TURNS = 4.0
#: turns checked out of every corridor exit before ordering (the cheapest by curve length)
PREFILL = 6
#: ordering rounds per group: each plans the transitions its tour uses and orders again with their true costs
ROUNDS = 12
#: sample spacing of curves and checks, in cells (validate_path's default step is 0.5)
_STEP_CELLS = 0.4
#: cells: points this close to a cell boundary count as on both sides of it (the files round to 2^-10 m)
_SNAP = 0.01


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class CoverageLeg:
    """One leg of a coverage route, in the map frame (metres).

    ``kind``: ``corridor``, ``turn`` or ``transfer``; ``xy`` (K, 2) points; ``heading`` (K,) the robot's yaw
    (rad, counter-clockwise from +x); ``reverse`` (K,) True where it drives backwards (Reeds–Shepp);
    ``parcel``/``corridor`` the corridor a corridor leg drives (else None); ``sharp``: a transfer whose
    heading jumps at an end (no curve fitted).
    """

    kind: str
    xy: np.ndarray
    heading: np.ndarray
    reverse: np.ndarray
    parcel: int | None = None
    corridor: int | None = None
    sharp: bool = False

    @property
    def length_m(self) -> float:
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum()) if len(self.xy) > 1 else 0.0


@dataclass(frozen=True)
class CoveragePlan:
    """A coverage route (:func:`coverage_plan`) and its figures.

    ``legs`` chained end to start; ``order``: the corridors driven, each ``parcel``, ``corridor`` (index),
    ``direction`` (0: first point to last of the row file's line, 1: the other way); ``skipped``: corridors
    not driven, each with its ``reason``; ``lower_bound_m``: see :meth:`to_dict`.
    """

    legs: list
    order: list
    skipped: list
    corridors_total: int
    lower_bound_m: float
    robot_radius: float
    turn_radius: float
    turns: str
    start: tuple
    return_to_start: bool
    notes: list = field(default_factory=list)

    @property
    def length_m(self) -> float:
        return float(sum(leg.length_m for leg in self.legs))

    @property
    def corridor_length_m(self) -> float:
        return float(sum(leg.length_m for leg in self.legs if leg.kind == "corridor"))

    @property
    def coverage(self) -> float:
        return len(self.order) / self.corridors_total if self.corridors_total else 0.0

    def to_dict(self) -> dict:
        """The report: ``corridors`` (``total``, ``covered``, ``coverage``, ``skipped`` with reasons),
        ``length_m``, ``corridor_length_m``, ``outside_share`` (share of the length outside corridors),
        ``lower_bound_m`` (the covered corridors' lengths, plus for every corridor but one the cheapest
        feasible turn or transfer out of it to another covered corridor: the largest of those is left out, as
        for the last corridor of any order; plus the straight-line distance from the start to the nearest
        corridor end, and back with ``return_to_start``), ``ratio`` (length / bound), leg counts by kind,
        ``sharp_transfers`` and the settings."""
        total = self.length_m
        kinds = {k: sum(leg.kind == k for leg in self.legs) for k in LEG_KINDS}
        lengths = {k: round(sum(leg.length_m for leg in self.legs if leg.kind == k), 3) for k in LEG_KINDS}
        return {
            "corridors": {"total": self.corridors_total, "covered": len(self.order),
                          "coverage": round(self.coverage, 4), "skipped": list(self.skipped)},
            "length_m": round(total, 3), "corridor_length_m": round(self.corridor_length_m, 3),
            "outside_share": round(1.0 - self.corridor_length_m / total, 4) if total > 0 else 0.0,
            "lower_bound_m": round(self.lower_bound_m, 3),
            "ratio": round(total / self.lower_bound_m, 4) if self.lower_bound_m > 0 else None,
            "legs": kinds, "leg_length_m": lengths,
            "sharp_transfers": sum(leg.sharp for leg in self.legs),
            "robot_radius_m": self.robot_radius, "turn_radius_m": self.turn_radius, "turns": self.turns,
            "start": [round(float(v), 3) for v in self.start], "return_to_start": self.return_to_start,
            "order": list(self.order), "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- geometry helpers
def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def _length(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0


def _point_at(xy: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` along a polyline (clipped to its ends)."""
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = min(max(s, 0.0), cum[-1])
    k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    t = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
    return xy[k] + t * (xy[k + 1] - xy[k])


def _resample(xy: np.ndarray, step: float) -> np.ndarray:
    """A polyline resampled every ``step`` metres or less (its corners kept)."""
    if len(xy) < 2:
        return xy
    seg = np.hypot(*np.diff(xy, axis=0).T)
    n = np.maximum(1, np.ceil(seg / step)).astype(np.int64)
    k = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.concatenate([xy[k] + frac[:, None] * (xy[k + 1] - xy[k]), xy[-1:]])


def _headings(xy: np.ndarray) -> np.ndarray:
    """Direction of travel at each point of a polyline (the next segment's; the last point: the last one's)."""
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]])


# --------------------------------------------------------------------------- the planner's context
class _Map:
    """The inflated map, with the checks and searches the planner needs (map frame in, map frame out)."""

    def __init__(self, grid, *, resolution, origin, robot_radius, unknown):
        from .plan import astar_searcher, free_components, free_space

        self.grid = grid
        self.res = float(resolution)
        self.ox, self.oy = float(origin[0]), float(origin[1])
        self.free = free_space(grid, robot_radius=robot_radius, resolution=self.res, unknown=unknown)
        self.H, self.W = self.free.shape
        self.labels, _ = free_components(self.free)
        self._search = None
        self._astar_searcher = astar_searcher

    def rc(self, xy) -> np.ndarray:
        """Map-frame points -> continuous (row, col) cell coordinates."""
        xy = np.asarray(xy, float).reshape(-1, 2)
        return np.stack([self.H - (xy[:, 1] - self.oy) / self.res - 0.5, (xy[:, 0] - self.ox) / self.res - 0.5],
                        axis=1)

    def cell(self, xy) -> tuple[int, int]:
        r, c = np.floor(self.rc(xy)[0] + 0.5).astype(int)
        return int(r), int(c)

    def label(self, xy) -> int:
        r, c = self.cell(xy)
        return int(self.labels[r, c]) if 0 <= r < self.H and 0 <= c < self.W else 0

    def free_at(self, xy) -> np.ndarray:
        """Whether each map-frame point lies on a free cell (False outside the map); a point within _SNAP cells
        of a cell boundary must be free on both sides (the files round coordinates to 2^-10 m)."""
        rc = self.rc(xy)
        ok = (rc[:, 0] >= -0.5 + _SNAP) & (rc[:, 1] >= -0.5 + _SNAP) & (rc[:, 0] <= self.H - 0.5 - _SNAP) \
            & (rc[:, 1] <= self.W - 0.5 - _SNAP)
        for dr in (-_SNAP, _SNAP):
            for dc in (-_SNAP, _SNAP):
                cells = np.clip(np.floor(rc + (dr + 0.5, dc + 0.5)).astype(np.int64), 0, [self.H - 1, self.W - 1])
                ok &= self.free[cells[:, 0], cells[:, 1]]
        return ok

    def free_along(self, xy) -> bool:
        """Every sample of the polyline (every _STEP_CELLS / 2 cells) on a free cell (see free_at)."""
        return bool(self.free_at(_resample(np.asarray(xy, float), 0.5 * _STEP_CELLS * self.res)).all())

    def segments_free(self, xy) -> bool:
        from .plan import segment_is_free

        rc = self.rc(xy)
        return all(segment_is_free(self.free, tuple(a), tuple(b)) for a, b in zip(rc[:-1], rc[1:]))

    def astar(self, p, q):
        """A* polyline (map frame, thinned to corners that stay free) from point p to point q, or None."""
        import cv2

        from .plan import cell_to_xy

        a, b = np.array(self.cell(p)), np.array(self.cell(q))
        margin = int(max(10.0, 0.5 * float(np.hypot(*(np.asarray(p) - q)))) / self.res)
        lo = np.maximum(np.minimum(a, b) - margin, 0)
        hi = np.minimum(np.maximum(a, b) + margin + 1, (self.H, self.W))
        found = None
        if (hi - lo).prod() < 0.25 * self.H * self.W:  # a window round the two first: most transfers are local
            found = self._astar_searcher(self.free[lo[0]:hi[0], lo[1]:hi[1]])(a - lo, b - lo)
            if found is not None:
                found = (found[0] + lo, found[1])
        if found is None:
            if self._search is None:
                self._search = self._astar_searcher(self.free)
            found = self._search(a, b)
        if found is None:
            return None
        cells = found[0]
        if len(cells) > 2:
            pts = cv2.approxPolyDP(cells[:, ::-1].astype(np.int32).reshape(-1, 1, 2), 0.5, False)[:, 0, ::-1]
            x, y = cell_to_xy(pts[:, 0], pts[:, 1], resolution=self.res, origin=(self.ox, self.oy),
                              shape=(self.H, self.W))
            if self.free_along(np.stack([x, y], axis=1)):
                cells = pts
        x, y = cell_to_xy(cells[:, 0], cells[:, 1], resolution=self.res, origin=(self.ox, self.oy),
                          shape=(self.H, self.W))
        line = np.concatenate([np.asarray(p, float)[None], np.stack([x, y], axis=1), np.asarray(q, float)[None]])
        keep = np.concatenate([[True], np.hypot(*np.diff(line, axis=0).T) > 1e-9])
        return line[keep]


class _Curves:
    """OMPL's Dubins or Reeds–Shepp curves between poses (x, y, yaw), interpolated to polylines."""

    def __init__(self, turns: str, radius: float, step: float):
        from ompl import base as ob

        self.space = ob.DubinsStateSpace(radius) if turns == "dubins" else ob.ReedsSheppStateSpace(radius)
        self.a, self.b, self.s = self.space.allocState(), self.space.allocState(), self.space.allocState()
        self.step = step

    def _set(self, p, q):
        self.a.setXY(float(p[0]), float(p[1]))
        self.a.setYaw(float(p[2]))
        self.b.setXY(float(q[0]), float(q[1]))
        self.b.setYaw(float(q[2]))

    def length(self, p, q) -> float:
        self._set(p, q)
        return float(self.space.distance(self.a, self.b))

    def curve(self, p, q):
        """(K, 3) poses along the curve from pose p to pose q (every ``step`` metres or less), and its length."""
        self._set(p, q)
        length = float(self.space.distance(self.a, self.b))
        n = max(2, int(math.ceil(length / self.step)) + 1)
        out = np.empty((n, 3))
        for i, t in enumerate(np.linspace(0.0, 1.0, n)):
            self.space.interpolate(self.a, self.b, float(t), self.s)
            out[i] = self.s.getX(), self.s.getY(), self.s.getYaw()
        out[0], out[-1] = p, q
        return out, length


def _reverse_flags(poses: np.ndarray) -> np.ndarray:
    """True where the motion to the next pose runs against the yaw (driving backwards)."""
    d = np.diff(poses[:, :2], axis=0)
    back = (d[:, 0] * np.cos(poses[:-1, 2]) + d[:, 1] * np.sin(poses[:-1, 2])) < -1e-9
    return np.concatenate([back, back[-1:]]) if len(back) else np.zeros(len(poses), bool)


# --------------------------------------------------------------------------- corridors
def _drive_line(m: _Map, xy: np.ndarray, tolerance: float):
    """How the robot drives a corridor: its mid-line where free, else an A* path within ``tolerance`` of it
    (ends the mid-line's); (line, None) or (None, reason)."""
    import cv2

    from .plan import astar_searcher, cell_to_xy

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
    cells = found[0] + (r0, c0)
    x, y = cell_to_xy(cells[:, 0], cells[:, 1], resolution=m.res, origin=(m.ox, m.oy), shape=(m.H, m.W))
    line = np.concatenate([xy[:1], np.stack([x, y], axis=1), xy[-1:]])
    if _off_line(line, xy) > tolerance or _off_line(xy, line) > tolerance or not m.free_along(line):
        return None, reason
    return line, None


def _off_line(p: np.ndarray, line: np.ndarray) -> float:
    """Largest distance of the points ``p`` (N, 2) to the polyline ``line`` (K, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18)[None], 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return float(np.hypot(*(p[:, None, :] - q).transpose(2, 0, 1)).min(axis=1).max())


def _end_pose(line: np.ndarray, at_end: bool, chord: float = 2.0):
    """Pose at an end of a drive line: its position, heading along the line over the last ``chord`` metres
    (outwards at the end, inwards at the start)."""
    L = _length(line)
    if at_end:
        a, b = _point_at(line, L - min(chord, L)), line[-1]
    else:
        a, b = line[0], _point_at(line, min(chord, L))
    p = line[-1] if at_end else line[0]
    return np.array([p[0], p[1], math.atan2(b[1] - a[1], b[0] - a[0])])


def _runout(m: "_Map", pose, R: float, limit: float = 10.0, step: float = 0.25) -> tuple[float, float]:
    """How far the robot drives straight on out of a corridor end before it turns: (clear, longest).

    ``longest``: the straight run-out from the pose along its heading that stays free (up to ``limit``
    metres); ``clear``: the first distance where the cross-section ``R`` either side is free too (the robot is
    out of the rows and can swing either way), else ``longest``."""
    d = np.array([math.cos(pose[2]), math.sin(pose[2])])
    perp = np.array([-d[1], d[0]])
    p0 = np.asarray(pose[:2], float)
    fine = _STEP_CELLS * m.res
    ray = p0 + np.arange(0.0, limit + 1e-9, fine)[:, None] * d
    ok = m.free_at(ray)
    longest = (np.argmin(ok) if not ok.all() else len(ok)) - 1
    if longest < 0:
        return 0.0, 0.0
    longest_m = math.floor(longest * fine / step) * step
    es = np.arange(0.0, longest_m + 1e-9, step)
    ts = np.linspace(-R, R, max(3, int(math.ceil(2 * R / fine)) + 1))
    pts = p0 + es[:, None, None] * d + ts[None, :, None] * perp
    clear = m.free_at(pts.reshape(-1, 2)).reshape(len(es), len(ts)).all(axis=1)
    if clear.any():
        return float(es[int(np.argmax(clear))]), float(longest_m)
    return float(longest_m), float(longest_m)


def _straight(p, e: float):
    """Poses from pose p straight along its heading for e metres (2 points), and the end pose."""
    q = np.array([p[0] + e * math.cos(p[2]), p[1] + e * math.sin(p[2]), p[2]])
    return np.stack([np.asarray(p, float), q]), q


# --------------------------------------------------------------------------- ordering
def _tour_cost(tour, M, head) -> float:
    return float(head[tour[0]] + sum(M[a, b] for a, b in zip(tour[:-1], tour[1:])))


def _exact_order(n: int, M: np.ndarray, head: np.ndarray) -> list:
    """Held–Karp over corridors with a direction each: the cheapest open tour (states 2c + d), exact."""
    S = 2 * n
    full = (1 << n) - 1
    INF = np.inf
    dp = np.full((1 << n, S), INF)
    back = np.full((1 << n, S), -1, np.int64)
    for s in range(S):
        dp[1 << (s // 2), s] = head[s]
    corr = np.arange(S) // 2
    for mask in range(1, 1 << n):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        cand = row[:, None] + M  # from state j (in mask) to state k
        inmask = ((mask >> corr) & 1).astype(bool)
        cand[~inmask, :] = INF
        best = cand.min(axis=0)
        arg = cand.argmin(axis=0)
        for k in np.flatnonzero(~inmask & np.isfinite(best)):
            nm = mask | (1 << (k // 2))
            if best[k] < dp[nm, k]:
                dp[nm, k] = best[k]
                back[nm, k] = arg[k]
    last = int(np.argmin(dp[full]))
    tour, mask = [last], full
    while True:
        prev = int(back[mask, tour[-1]])
        if prev < 0:
            break
        mask ^= 1 << (tour[-1] // 2)
        tour.append(prev)
    return tour[::-1]


def _greedy_order(n: int, M: np.ndarray, head: np.ndarray) -> list:
    s = int(np.argmin(head))
    tour, used = [s], {s // 2}
    while len(tour) < n:
        row = M[tour[-1]].copy()
        for c in used:
            row[2 * c:2 * c + 2] = np.inf
        nxt = int(np.argmin(row))
        tour.append(nxt)
        used.add(nxt // 2)
    return tour


def _improve(tour: list, M: np.ndarray, head: np.ndarray, max_rounds: int = 50) -> list:
    """2-opt with segment reversal (each corridor in it flipped: the inner costs stay, M[a, b] = M[b^1, a^1])
    and or-opt of single corridors (flipped or not), until no move gains."""
    t = np.array(tour)
    n = len(t)
    for _ in range(max_rounds):
        gained = False
        for i in range(n):  # reverse t[i..j]
            j = np.arange(i, n)
            before = (head[t[i]] if i == 0 else M[t[i - 1], t[i]])
            after_old = np.where(j < n - 1, M[t[j], t[np.minimum(j + 1, n - 1)]], 0.0)
            new_first = t[j] ^ 1
            before_new = head[new_first] if i == 0 else M[t[i - 1], new_first]
            after_new = np.where(j < n - 1, M[t[i] ^ 1, t[np.minimum(j + 1, n - 1)]], 0.0)
            delta = before_new + after_new - before - after_old
            k = int(np.argmin(delta))
            if delta[k] < -1e-9:
                jj = int(j[k])
                t[i:jj + 1] = t[i:jj + 1][::-1] ^ 1
                gained = True
        for i in range(n):  # move corridor t[i] (maybe flipped) to another place
            s = t[i]
            if i == 0:
                removed = head[t[1]] - head[s] - M[s, t[1]]
            elif i == n - 1:
                removed = -M[t[i - 1], s]
            else:
                removed = M[t[i - 1], t[i + 1]] - M[t[i - 1], s] - M[s, t[i + 1]]
            rest = np.delete(t, i)
            best, best_tour = -1e-9, None
            for v in (s, s ^ 1):
                ins = np.empty(n)
                ins[0] = head[v] + M[v, rest[0]] - head[rest[0]]
                ins[n - 1] = M[rest[-1], v]
                ins[1:n - 1] = M[rest[:-1], v] + M[v, rest[1:]] - M[rest[:-1], rest[1:]]
                if v == s:
                    ins[i] = np.inf  # where it was
                p = int(np.argmin(ins))
                if removed + ins[p] < best:
                    best, best_tour = removed + ins[p], np.insert(rest, p, v)
            if best_tour is not None:
                t = best_tour
                gained = True
        if not gained:
            break
    return t.tolist()


# --------------------------------------------------------------------------- the plan
def _check_args(grid, corridors, resolution, origin, robot_radius, turn_radius, turns, start, corridor_tolerance):
    if turns not in TURN_MODELS:
        raise UsageError(f"turns == {turns!r}, must be one of {', '.join(map(repr, TURN_MODELS))}.")
    for name, v, zero in (("resolution", resolution, False), ("robot_radius", robot_radius, True),
                          ("turn_radius", turn_radius, False), ("corridor_tolerance", corridor_tolerance, False)):
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise UsageError(f"{name} == {v!r}, must be a number.") from None
        if not math.isfinite(f) or f < 0 or (f == 0 and not zero):
            raise UsageError(f"{name} == {v}, must be a finite number {'>=' if zero else '>'} 0.")
    try:
        o = np.asarray(origin, float).ravel()
    except (TypeError, ValueError):
        o = np.zeros(0)
    if len(o) not in (2, 3) or not np.isfinite(o).all():
        raise UsageError(f"origin == {origin!r}, must be (x, y) or (x, y, yaw) finite metres.")
    if start is not None:
        try:
            s = np.asarray(start, float).ravel()
        except (TypeError, ValueError):
            s = np.zeros(0)
        if len(s) != 2 or not np.isfinite(s).all():
            raise UsageError(f"start == {start!r}, must be a pair of finite map-frame metres (x, y).")
    if not isinstance(corridors, (list, tuple)):
        raise UsageError(f"corridors must be a list of dicts with 'xy', not {type(corridors).__name__}.")
    for k, c in enumerate(corridors):
        xy = np.asarray(c.get("xy") if isinstance(c, dict) else None, dtype=object)
        try:
            xy = np.asarray(c["xy"], float)
        except (TypeError, ValueError, KeyError):
            raise UsageError(f"corridor {k}: 'xy' must be a (K, 2) array of map-frame metres.") from None
        if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 2 or not np.isfinite(xy).all():
            raise UsageError(f"corridor {k}: 'xy' must be a (K, 2) array of finite map-frame metres with K >= 2, "
                             f"not shape {xy.shape}.")


def coverage_plan(grid, corridors: list, *, resolution: float, origin, robot_radius: float = 0.35,
                  turn_radius: float = 1.5, start=None, return_to_start: bool = False, turns: str = "dubins",
                  corridor_tolerance: float = 0.3, unknown: str = "obstacle") -> CoveragePlan:
    """A route that drives every reachable corridor once (see the module docstring).

    Parameters
    ----------
    grid : (H, W) int array
        Occupancy grid (-1 unknown, 0 free, 100 occupied), row 0 at the top.
    corridors : list of dict
        ``xy`` ((K, 2) map-frame mid-line points), ``parcel``, ``index``, as
        :func:`vinemap.io.vector.read_corridors` gives them (shifted to the map frame).
    resolution : float
        Metres per cell.
    origin : (x, y) or (x, y, yaw)
        The map's lower-left corner, map frame.
    robot_radius : float
        Metres; every leg keeps a disc of this radius off obstacles (and unknown cells).
    turn_radius : float
        The robot's smallest turning radius, metres.
    start : (x, y) or None
        Map-frame start point.  None: the corridor end nearest the map's lower-left corner among the corridors of
        the free area that holds the most corridors (the route then starts by driving that corridor).
    return_to_start : bool
        End with a transfer back to the start.
    turns : {'dubins', 'reeds-shepp'}
        Forward-only turns, or turns that may reverse (k-turns).
    corridor_tolerance : float
        Metres: where the robot cannot follow a mid-line it may keep this close to it instead.
    unknown : {'obstacle', 'free'}
        How unknown cells count.

    Returns
    -------
    CoveragePlan

    Raises
    ------
    UsageError
        Bad parameters or corridors.
    NoPathError
        The start lies outside the map or is blocked for the robot.
    """
    _check_args(grid, corridors, resolution, origin, robot_radius, turn_radius, turns, start, corridor_tolerance)
    m = _Map(grid, resolution=resolution, origin=origin, robot_radius=robot_radius, unknown=unknown)
    R = float(turn_radius)
    curves = _Curves(turns, R, step=_STEP_CELLS * m.res)
    # with reversing allowed, the forward curves are turns too (the shortest Reeds-Shepp curve may be blocked
    # where a forward loop is free)
    forward = _Curves("dubins", R, step=_STEP_CELLS * m.res) if turns == "reeds-shepp" else None
    skipped, lines, keys = [], [], []
    for c in corridors:
        xy = np.asarray(c["xy"], float)
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
        xy = xy[keep]
        key = {"parcel": c.get("parcel"), "corridor": c.get("index")}
        line, reason = (None, "a corridor of zero length") if len(xy) < 2 else _drive_line(m, xy, corridor_tolerance)
        if line is None:
            skipped.append(dict(key, reason=reason))
            continue
        lines.append(line)
        keys.append(key)
    n = len(lines)
    notes: list = []
    # the free area the route runs in
    areas = np.array([m.label(ln[0]) for ln in lines], int)
    if start is not None:
        sx, sy = float(start[0]), float(start[1])
        r, cc = m.cell((sx, sy))
        if not (0 <= r < m.H and 0 <= cc < m.W):
            raise NoPathError(f"start ({sx:g}, {sy:g}) lies outside the map")
        if not m.free[r, cc]:
            raise NoPathError(f"start ({sx:g}, {sy:g}) is blocked for a {float(robot_radius):g} m robot (an "
                              f"obstacle{'' if unknown == 'free' else ' or unknown cell'} within its radius)")
        area = int(m.labels[r, cc])
        start_xy = np.array([sx, sy])
    elif n:
        vals, counts = np.unique(areas, return_counts=True)
        area = int(vals[np.argmax(counts)])
        ends = [(float(np.hypot(ln[e][0] - m.ox, ln[e][1] - m.oy)), k, e) for k, ln in enumerate(lines)
                for e in (0, -1) if areas[k] == area]
        _, k0, e0 = min(ends)
        start_xy = lines[k0][e0].copy()
    else:
        area, start_xy = 0, np.array([m.ox, m.oy], float)
    use = []
    for k in range(n):
        if areas[k] != area:
            skipped.append(dict(keys[k], reason="not reachable from the start (another free area of the map)"))
        else:
            use.append(k)
    lines = [lines[k] for k in use]
    keys = [keys[k] for k in use]
    n = len(lines)
    # states: 2c + d, d = 0 drives the line as given, 1 the other way
    E = np.empty((2 * n, 3))
    X = np.empty((2 * n, 3))
    for c, ln in enumerate(lines):
        E[2 * c] = _end_pose(ln, False)
        X[2 * c] = _end_pose(ln, True)
        E[2 * c + 1] = X[2 * c] + (0, 0, np.pi)
        X[2 * c + 1] = E[2 * c] + (0, 0, np.pi)
    E[:, 2], X[:, 2] = _wrap(E[:, 2]), _wrap(X[:, 2])
    corr_len = np.array([_length(ln) for ln in lines])
    run = np.array([_runout(m, X[a], R) for a in range(2 * n)]).reshape(-1, 2)  # per exit; entry b: run[b ^ 1]
    reach = max(8.0 * R, 15.0)
    optimistic: dict = {}  # (a, b) -> curve length for entries within reach of the exit
    if n:
        from scipy.spatial import cKDTree

        tree = cKDTree(E[:, :2])
        for a in range(2 * n):
            for b in tree.query_ball_point(X[a, :2], reach):
                if b // 2 != a // 2:
                    optimistic[a, b] = curves.length(X[a], E[b])
    legs_cache: dict = {}  # (a, b) canonical -> (cost, leg)

    def canonical(a, b):
        return min((a, b), (b ^ 1, a ^ 1))

    def transfer(p, q, run_p=0.0, run_q=0.0):
        """A* transfer from pose p to pose q (either may be a bare point: no heading to match), with a curve onto
        and off the A* path where one fits, after a straight run-out of ``run_p`` metres from p and before a
        run-in of ``run_q`` to q; (cost, leg) or None."""
        p0, q0 = np.asarray(p, float), np.asarray(q, float)
        if len(p0) == 3 and run_p > 0:
            p = _straight(p0, run_p)[1]
        if len(q0) == 3 and run_q > 0:
            q = _straight(q0 + (0, 0, np.pi), run_q)[1] - (0, 0, np.pi)
        path = m.astar(p[:2], q[:2])
        if path is None:
            return None
        path = _resample(path, 0.25)
        total = _length(path)
        seg = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        head_poses, i0, sharp = None, 0, False
        if len(p) == 3 and total > 0:
            for s1 in (2 * R, 3 * R, 4 * R, 6 * R):
                if s1 > total * 0.5 and s1 != 2 * R:
                    break
                i = min(int(np.searchsorted(seg, min(s1, total))), len(path) - 1)
                j = min(i + 4, len(path) - 1)
                h = math.atan2(*(path[j] - path[max(i - 4, 0)])[::-1])
                poses, _ = curves.curve(p, (path[i][0], path[i][1], h))
                if m.free_along(poses[:, :2]):
                    head_poses, i0 = poses, i
                    break
            sharp |= head_poses is None
        tail_poses, i1 = None, len(path) - 1
        if len(q) == 3 and total > 0:
            for s2 in (2 * R, 3 * R, 4 * R, 6 * R):
                i = max(int(np.searchsorted(seg, max(total - s2, 0.0))), i0)
                if total - s2 < seg[i0] and s2 != 2 * R:
                    break
                h = math.atan2(*(path[min(i + 4, len(path) - 1)] - path[max(i - 4, 0)])[::-1])
                poses, _ = curves.curve((path[i][0], path[i][1], h), q)
                if m.free_along(poses[:, :2]):
                    tail_poses, i1 = poses, i
                    break
            sharp |= tail_poses is None
        mid = path[i0:i1 + 1]
        parts_xy = [head_poses[:, :2]] if head_poses is not None else []
        parts_h = [head_poses[:, 2]] if head_poses is not None else []
        parts_r = [_reverse_flags(head_poses)] if head_poses is not None else []
        if len(mid) > 1:
            parts_xy.append(mid)
            parts_h.append(_headings(mid))
            parts_r.append(np.zeros(len(mid), bool))
        if tail_poses is not None:
            parts_xy.append(tail_poses[:, :2])
            parts_h.append(tail_poses[:, 2])
            parts_r.append(_reverse_flags(tail_poses))
        if not parts_xy:
            parts_xy, parts_h, parts_r = [path], [_headings(path)], [np.zeros(len(path), bool)]
        if len(p0) == 3 and run_p > 0:
            parts_xy.insert(0, p0[None, :2])
            parts_h.insert(0, p0[2:3])
            parts_r.insert(0, np.zeros(1, bool))
        if len(q0) == 3 and run_q > 0:
            parts_xy.append(q0[None, :2])
            parts_h.append(q0[2:3])
            parts_r.append(np.zeros(1, bool))
        xy = np.concatenate(parts_xy)
        keep = np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])
        leg = CoverageLeg("transfer", xy[keep], _wrap(np.concatenate(parts_h)[keep]), np.concatenate(parts_r)[keep],
                          sharp=sharp)
        if not m.free_along(leg.xy):  # a curve or run-out clipped a corner: the bare A* path, heading jumps
            bare = m.astar(p0[:2], q0[:2])
            if bare is None or not m.free_along(bare):
                return None
            leg = CoverageLeg("transfer", bare, _wrap(_headings(bare)), np.zeros(len(bare), bool), sharp=True)
            sharp = True
        cost = leg.length_m + (SHARP_PENALTY_TURNS * math.pi * R if sharp else 0.0)
        return cost, leg

    turn_cache: dict = {}  # (a, b) canonical -> (curve length, turn leg or None where the curve is blocked)

    def turn(key):
        """The turn from the exit of state ka to the entry of kb: the curve itself, else a straight run-out out
        of the rows, the curve, and a straight run-in (the shortest of those that is free)."""
        if key not in turn_cache:
            ka, kb = key
            best = None
            ra, rb = run[ka, 0], run[kb ^ 1, 0]
            la, lb = run[ka, 1], run[kb ^ 1, 1]
            u = np.array([math.cos(X[ka, 2]), math.sin(X[ka, 2])])
            sa, sb = float(X[ka, :2] @ u), float(E[kb, :2] @ u)
            top = max(sa + ra, sb + rb)  # both ends out of the rows, level with each other across them
            variants = [(0.0, 0.0), (ra, rb)] + [(top + x - sa, top + x - sb) for x in (0.0, 0.5 * R, R, 2 * R)]
            variants = list(dict.fromkeys((round(ea, 3), round(eb, 3)) for ea, eb in variants
                                          if 0 <= ea <= la + 1e-9 and 0 <= eb <= lb + 1e-9))
            length0 = None
            tries = [(curves, ea, eb) for ea, eb in variants]
            if forward is not None:
                tries.insert(1, (forward, 0.0, 0.0))
            for space, ea, eb in tries:
                out, p = _straight(X[ka], ea)
                back, q = _straight(E[kb] + (0, 0, np.pi), eb)
                q = q - (0, 0, np.pi)
                poses, length = space.curve(p, q)
                length0 = length if length0 is None else length0
                poses = np.concatenate([out[:1], poses, back[::-1][1:] - (0, 0, np.pi)]) if (ea or eb) else poses
                if eb:
                    poses[-1, 2] = E[kb, 2]
                total = length + ea + eb
                if (best is None or total < best[0]) and m.free_along(poses[:, :2]):
                    best = (total, poses)
                    if ea == 0 and eb == 0 and space is curves:
                        break  # the curve alone: the shortest there is
            if best is None:
                turn_cache[key] = (length0, None)
            else:
                poses = best[1]
                keep = np.concatenate([[True], np.hypot(*np.diff(poses[:, :2], axis=0).T) > 1e-9])
                poses = poses[keep]
                leg = CoverageLeg("turn", poses[:, :2], _wrap(poses[:, 2]), _reverse_flags(poses))
                turn_cache[key] = (leg.length_m, leg)  # the polyline's length, as the route is measured
        return turn_cache[key]

    def true_cost(a, b, turn_only=False):
        """(cost, leg) of the transition from the exit of state a to the entry of state b (inf, None if none);
        with ``turn_only``, None when the curve is blocked and the transfer is not known yet."""
        key = canonical(a, b)
        if key not in legs_cache:
            ka, kb = key
            got = None
            if (ka, kb) in optimistic or np.hypot(*(X[ka, :2] - E[kb, :2])) <= reach:
                length, leg = turn(key)
                got = None if leg is None else (length, leg)
            if got is None:
                if turn_only:
                    return None
                got = transfer(X[ka], E[kb], run[ka, 0], run[kb ^ 1, 0]) or (np.inf, None)
            legs_cache[key] = got
        cost, leg = legs_cache[key]
        if leg is not None and key != (a, b):  # driven the other way round
            leg = CoverageLeg(leg.kind, leg.xy[::-1], _wrap(leg.heading[::-1] + np.pi), leg.reverse[::-1],
                              sharp=leg.sharp)
        return cost, leg

    def join(a, b):
        """From the exit of state a to the entry of state b across parcels: a curve where one is free and near,
        else a transfer."""
        p, q = X[a], E[b]
        if np.hypot(*(p[:2] - q[:2])) <= reach:
            poses, length = curves.curve(p, q)
            if m.free_along(poses[:, :2]):
                return length, CoverageLeg("turn", poses[:, :2], _wrap(poses[:, 2]), _reverse_flags(poses))
        return transfer(p, q, run[a, 0], run[b ^ 1, 0])

    def est(a, b):
        """The ordering's guess of a transition not yet planned: the curve's length, or where the curve is known
        to be blocked, a sharp transfer's price (so tours avoid those until they are planned)."""
        v = optimistic.get((a, b))
        d = float(np.hypot(*(X[a, :2] - E[b, :2])))
        if v is None:
            return d
        known = turn_cache.get(canonical(a, b))
        if known is not None and known[1] is None:
            return max(v, d) + SHARP_PENALTY_TURNS * math.pi * R
        return v

    # lower bound: the cheapest feasible way out of each corridor (lazy: optimistic costs, then true ones)
    min_out = np.full(n, np.inf)
    if n > 1:
        by_exit: dict = {}
        for (a, b), v in optimistic.items():
            by_exit.setdefault(a, []).append((v, b))
        for c in range(n):
            heap = [(v, a, b, 0) for a in (2 * c, 2 * c + 1) for v, b in by_exit.get(a, [])]
            if not heap:  # nothing within reach: the nearest entries of other corridors by straight line
                d = np.hypot(*(E[:, :2][None] - X[2 * c:2 * c + 2, :2][:, None]).transpose(2, 0, 1))
                d[:, 2 * c:2 * c + 2] = np.inf
                for flat in np.argsort(d, axis=None)[:8]:
                    a, b = divmod(int(flat), 2 * n)
                    heap.append((float(d[a, b]), 2 * c + a, b, 0))
            heapq.heapify(heap)
            while heap:  # stage 0: the curve unchecked, 1: the curve blocked, the transfer not planned, 2: final
                v, a, b, stage = heapq.heappop(heap)
                if stage == 2:
                    min_out[c] = v
                    break
                got = true_cost(a, b, turn_only=stage == 0)
                if got is None:
                    heapq.heappush(heap, (v, a, b, 1))
                elif np.isfinite(got[0]):
                    heapq.heappush(heap, (got[0], a, b, 2))
    # the cheapest few turns out of every exit, checked before ordering (the tours mostly use those)
    by_exit_all: dict = {}
    for (a, b), v in optimistic.items():
        by_exit_all.setdefault(a, []).append((v, b))
    for a, lst in by_exit_all.items():
        for v, b in sorted(lst)[:PREFILL]:
            true_cost(a, b, turn_only=True)
    # groups: a parcel's corridors (the area is one already)
    groups: dict = {}
    for c, key in enumerate(keys):
        groups.setdefault(key["parcel"], []).append(c)
    group_tours = {}
    first = None  # the group of the corridor end nearest the start: its tour starts with the way from the start
    if n:
        near = int(np.argmin(np.hypot(*(E[:, :2] - start_xy).T)))
        first = keys[near // 2]["parcel"]
    for g, members in groups.items():
        k = len(members)
        states = np.array([2 * c + d for c in members for d in (0, 1)])
        tour = None
        head = np.hypot(*(E[states, :2] - start_xy).T) if g == first else np.zeros(2 * k)
        for rnd in range(ROUNDS):
            M = np.array([[np.inf if sa // 2 == sb // 2 else (legs_cache.get(canonical(sa, sb), (None,))[0]
                                                               if canonical(sa, sb) in legs_cache else est(sa, sb))
                           for sb in states] for sa in states], float)
            M = np.where(np.isfinite(M) | (np.arange(2 * k)[:, None] // 2 == np.arange(2 * k)[None] // 2), M, 1e9)
            if k == 1:
                local = [int(np.argmin(head))]
            elif k <= EXACT_MAX:
                local = _exact_order(k, M, head)
            else:
                local = _improve(tour if tour is not None else _greedy_order(k, M, head), M, head)
            changed = False
            for sa, sb in zip(local[:-1], local[1:]):
                was = M[sa, sb]
                cost, _ = true_cost(int(states[sa]), int(states[sb]))
                if not math.isclose(cost, was, rel_tol=1e-9, abs_tol=1e-9) and not (cost == np.inf and was >= 1e9):
                    changed = True
            tour = local
            if not changed:
                break
        group_tours[g] = [int(states[s]) for s in tour]
    # chain the groups from the start, nearest first (each group's tour may be driven backwards, flipped)
    legs: list = []
    order: list = []
    pos = (float(start_xy[0]), float(start_xy[1]))
    pose, last = None, None  # heading unknown at the start
    remaining = dict(group_tours)
    at_start_corridor = start is None and n > 0

    def corridor_leg(s):
        c, d = divmod(s, 2)
        ln = lines[c] if d == 0 else lines[c][::-1]
        return CoverageLeg("corridor", ln, _wrap(_headings(ln)), np.zeros(len(ln), bool), keys[c]["parcel"],
                           keys[c]["corridor"])

    while remaining:
        best = None
        for g, tour in remaining.items():
            if g == first and not legs:
                best = (0.0, g, tour)  # ordered from the start already
                break
            for t in (tour, [s ^ 1 for s in tour[::-1]]):
                d = 0.0 if at_start_corridor and np.allclose(E[t[0], :2], start_xy) else \
                    float(np.hypot(*(E[t[0], :2] - pos)))
                if best is None or d < best[0]:
                    best = (d, g, t)
        _, g, tour = best
        del remaining[g]
        for i, s in enumerate(tour):
            if not legs and np.allclose(E[s, :2], start_xy):
                pass  # the route starts at this corridor's entry
            elif i == 0:
                p = pose if pose is not None else np.array([pos[0], pos[1]])
                got = transfer(p, E[s], 0.0, run[s ^ 1, 0]) if pose is None else join(last, s)
                if got is None or not np.isfinite(got[0]):
                    skipped += [dict(keys[x // 2], reason="no transfer to its parcel found on the map")
                                for x in tour]
                    break
                legs.append(got[1])
            else:
                cost, leg = true_cost(tour[i - 1], s)
                if leg is None:
                    skipped += [dict(keys[x // 2], reason="no turn or transfer to it from the corridor before")
                                for x in tour[i:]]
                    break
                legs.append(leg)
            legs.append(corridor_leg(s))
            order.append({"parcel": keys[s // 2]["parcel"], "corridor": keys[s // 2]["corridor"],
                          "direction": s % 2})
            pose, last = X[s], s
            pos = (float(X[s, 0]), float(X[s, 1]))
        at_start_corridor = False
    if return_to_start and legs:
        got = transfer(pose, np.asarray(start_xy, float), run[last, 0])
        if got is None:
            notes.append("no way back to the start found on the map")
        else:
            legs.append(got[1])
    # the bound: corridors + cheapest ways out (all but the largest) + straight lines to and from the start
    covered = [c for c in range(n) if any(o["parcel"] == keys[c]["parcel"] and o["corridor"] == keys[c]["corridor"]
                                          for o in order)] if n else []
    bound = float(corr_len[covered].sum()) if covered else 0.0
    outs = np.sort(min_out[covered])[:-1] if len(covered) > 1 else np.zeros(0)
    if len(outs) and not np.isfinite(outs).all():
        notes.append("some corridors have no feasible way out within reach; the bound leaves them out")
    bound += float(outs[np.isfinite(outs)].sum())
    if covered and start is not None:
        ends = np.concatenate([E[[2 * c for c in covered], :2], X[[2 * c for c in covered], :2]])
        near = float(np.hypot(*(ends - start_xy).T).min())
        bound += near * (2 if return_to_start else 1)
    elif covered and return_to_start:
        bound += 0.0
    return CoveragePlan(legs, order, skipped, len(corridors), bound, float(robot_radius), R, turns,
                        (float(start_xy[0]), float(start_xy[1])), bool(return_to_start), notes)



# --------------------------------------------------------------------------- files
#: coordinates are written as multiples of this (metres): exact float32 values below 2 ** 14 m
QUANTUM = 2.0 ** -10


def _q(v, offset) -> float:
    """A coordinate minus the frame offset, rounded to a multiple of QUANTUM (exact in float32 for |v| < 16384)."""
    return float(np.round((float(v) - offset) / QUANTUM) * QUANTUM)


def coverage_feature_collection(plan: CoveragePlan, *, frame: str, offset=(0.0, 0.0), name: str = "cover") -> dict:
    """The route as GeoJSON: one ``LineString`` per leg (``properties``: ``leg`` index, ``kind``, ``length_m``,
    ``parcel``/``corridor`` for corridor legs, ``sharp`` for transfers), in ``frame`` (the map frame minus
    ``offset``, as :func:`vinemap.routes.route_feature_collection` writes the route graph); coordinates are
    multiples of 2^-10 m, so float32 holds them exactly.  ``vinemap`` beside the features holds the frame, its
    origin and the report (:meth:`CoveragePlan.to_dict`)."""
    ox, oy = float(offset[0]), float(offset[1])
    feats = []
    for k, leg in enumerate(plan.legs):
        props = {"leg": k, "kind": leg.kind, "length_m": round(leg.length_m, 3)}
        if leg.kind == "corridor":
            props.update(parcel=leg.parcel, corridor=leg.corridor)
        if leg.kind == "transfer":
            props["sharp"] = bool(leg.sharp)
        coords = [[_q(x, ox), _q(y, oy)] for x, y in leg.xy]
        feats.append({"type": "Feature", "properties": props,
                      "geometry": {"type": "LineString", "coordinates": coords if len(coords) > 1 else coords * 2}})
    return {"type": "FeatureCollection", "name": name,
            "vinemap": {"kind": "coverage", "frame": frame, "frame_origin": [ox, oy], "report": plan.to_dict()},
            "features": feats}


def coverage_csv(plan: CoveragePlan, *, offset=(0.0, 0.0)) -> bytes:
    """The route as CSV: ``x,y,heading,leg,kind,reverse`` per point (metres in the frame of ``offset``, heading
    in radians counter-clockwise from +x, the leg's index and kind, 1 where the robot reverses)."""
    ox, oy = float(offset[0]), float(offset[1])
    lines = ["x,y,heading,leg,kind,reverse"]
    for k, leg in enumerate(plan.legs):
        for (x, y), h, r in zip(leg.xy, leg.heading, leg.reverse):
            lines.append(f"{_q(x, ox):.4f},{_q(y, oy):.4f},{float(h):.5f},{k},{leg.kind},{int(bool(r))}")
    return ("\n".join(lines) + "\n").encode("ascii")


def nav2_waypoints(plan: CoveragePlan, *, frame: str, offset=(0.0, 0.0), spacing: float = 5.0) -> str:
    """The route as the goal of nav2's ``FollowWaypoints`` action, in ROS 2 message YAML.

    ``poses``: a list of ``geometry_msgs/PoseStamped`` (``header.frame_id`` = ``frame``; ``pose.position``
    x, y, z = 0; ``pose.orientation`` the quaternion of the heading about z: x = y = 0, z = sin(h / 2),
    w = cos(h / 2)): every leg's end points and points every ``spacing`` metres along it (every metre on turns,
    which bend).  ``ros2 action send_goal /follow_waypoints nav2_msgs/action/FollowWaypoints "$(cat FILE)"``
    sends it as it is."""
    ox, oy = float(offset[0]), float(offset[1])
    poses = []
    for leg in plan.legs:
        step = 1.0 if leg.kind == "turn" else spacing
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(leg.xy, axis=0).T))])
        marks, nxt = [], 0.0
        for i, v in enumerate(s):
            if v >= nxt or i == len(s) - 1:
                marks.append(i)
                nxt = v + step
        for i in marks:
            x, y, h = _q(leg.xy[i, 0], ox), _q(leg.xy[i, 1], oy), float(leg.heading[i])
            if poses and abs(poses[-1][0] - x) < 1e-6 and abs(poses[-1][1] - y) < 1e-6:
                continue
            poses.append((x, y, h))
    out = ["# nav2_msgs/action/FollowWaypoints goal written by vinemap cover", "poses:"]
    for x, y, h in poses:
        out += [f"- header: {{frame_id: {frame}}}",
                "  pose:",
                f"    position: {{x: {x!r}, y: {y!r}, z: 0.0}}",
                f"    orientation: {{x: 0.0, y: 0.0, z: {math.sin(h / 2):.9f}, w: {math.cos(h / 2):.9f}}}"]
    return "\n".join(out) + "\n"


def check_coverage_route(grid, doc: dict, *, resolution: float, origin, robot_radius: float = 0.35,
                         corridors: list | None = None, tolerance: float = 0.3, chain_tolerance: float = 0.01,
                         unknown: str = "obstacle") -> dict:
    """Check a coverage route (a GeoJSON document as :func:`coverage_feature_collection` writes it) on a map.

    * every leg is a LineString of finite coordinates with a ``kind`` of :data:`LEG_KINDS`, free for a disc
      robot of ``robot_radius`` (:func:`vinemap.plan.validate_path` on the inflated map);
    * the legs are chained: each starts within ``chain_tolerance`` metres of where the one before ends;
    * with ``corridors`` (map frame), every corridor leg lies within ``tolerance`` metres of the mid-line of the
      corridor it names (``parcel``, ``corridor``), and that mid-line within ``tolerance`` of the leg.

    Coordinates are read in the document's frame and shifted by its ``vinemap.frame_origin``.  Returns a dict:
    ``legs``, ``blocked_legs``, ``broken_chain`` and ``off_corridor`` (leg indices), ``failures`` (one line
    each; empty when the route holds).
    """
    from .plan import free_space, validate_path

    failures: list = []
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        return {"legs": 0, "blocked_legs": [], "broken_chain": [], "off_corridor": [],
                "failures": ["not a GeoJSON FeatureCollection (no features array)"]}
    meta = doc.get("vinemap") if isinstance(doc.get("vinemap"), dict) else {}
    try:
        off = np.asarray(meta.get("frame_origin", [0.0, 0.0]), float).reshape(2)
    except (TypeError, ValueError):
        off = np.zeros(2)
        failures.append("vinemap.frame_origin is not a pair of numbers")
    legs = []
    for k, f in enumerate(feats):
        g = f.get("geometry") if isinstance(f, dict) else None
        props = f.get("properties") if isinstance(f, dict) and isinstance(f.get("properties"), dict) else {}
        try:
            if not isinstance(g, dict) or g.get("type") != "LineString":
                raise ValueError
            xy = np.asarray(g["coordinates"], float)
            if xy.ndim != 2 or xy.shape[1] < 2 or len(xy) < 2 or not np.isfinite(xy[:, :2]).all():
                raise ValueError
        except (TypeError, ValueError, KeyError):
            failures.append(f"feature {k}: not a LineString of finite coordinates")
            continue
        if props.get("kind") not in LEG_KINDS:
            failures.append(f"feature {k}: kind {props.get('kind')!r} is not one of {', '.join(LEG_KINDS)}")
        legs.append((k, xy[:, :2] + off, props))
    if not legs:
        failures.append("the route has no legs")
    res = float(resolution)
    free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    H = free.shape[0]
    ox, oy = float(origin[0]), float(origin[1])
    blocked, broken, off_corridor = [], [], []
    for k, xy, _ in legs:
        rc = np.stack([H - (xy[:, 1] - oy) / res - 0.5, (xy[:, 0] - ox) / res - 0.5], axis=1)
        try:
            validate_path(free, rc)
        except NoPathError:
            blocked.append(k)
    for (k0, a, _), (k1, b, _) in zip(legs[:-1], legs[1:]):
        if np.hypot(*(a[-1] - b[0])) > chain_tolerance:
            broken.append(k1)
    if blocked:
        failures.append(f"{len(blocked)} leg(s) not free for a {robot_radius:g} m robot, e.g. leg {blocked[0]}")
    if broken:
        failures.append(f"{len(broken)} leg(s) do not start where the leg before ends, e.g. leg {broken[0]}")
    if corridors is not None:
        by_key: dict = {}
        for c in corridors:
            by_key.setdefault((c.get("parcel"), c.get("index")), []).append(np.asarray(c["xy"], float))
        for k, xy, props in legs:
            if props.get("kind") != "corridor":
                continue
            mids = by_key.get((props.get("parcel"), props.get("corridor")), [])
            if not any(_off_line(xy, mid) <= tolerance and _off_line(mid, xy) <= tolerance for mid in mids):
                off_corridor.append(k)
        if off_corridor:
            failures.append(f"{len(off_corridor)} corridor leg(s) further than {tolerance:g} m from their corridor's "
                            f"mid-line (or naming no corridor of the row file), e.g. leg {off_corridor[0]}")
    return {"legs": len(legs), "blocked_legs": blocked, "broken_chain": broken, "off_corridor": off_corridor,
            "failures": failures}
