"""The coverage plan itself: :func:`coverage_plan` (see :mod:`vinemap.cover` for the method)."""

from __future__ import annotations

import heapq
import math

import numpy as np

from ..errors import NoPathError, UsageError
from .model import TURN_MODELS, CoverageLeg, CoveragePlan, headings, polyline_length, wrap
from .order import EXACT_MAX, chain_order, exact_order, greedy_order, improve
from .space import MapSpace, drive_line, end_pose, runout
from .turns import SHARP_PENALTY_TURNS, Transitions

__all__ = ["coverage_plan", "PREFILL", "ROUNDS"]

#: turns checked out of every corridor exit before ordering (the cheapest by curve length)
PREFILL = 6
#: ordering rounds per group: each plans the transitions its tour uses and orders again with their true costs
ROUNDS = 12
#: corridors whose way out the bound looks for beyond the turn reach: this many nearest entries
FAR_CANDIDATES = 8


def check_arguments(grid, corridors, resolution, origin, robot_radius, turn_radius, turns, start, corridor_tolerance):
    """Raise UsageError for parameters :func:`coverage_plan` cannot take."""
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
    check_arguments(grid, corridors, resolution, origin, robot_radius, turn_radius, turns, start, corridor_tolerance)
    m = MapSpace(grid, resolution=resolution, origin=origin, robot_radius=robot_radius, unknown=unknown)
    planner = _Planner(m, corridors, float(turn_radius), turns, corridor_tolerance)
    planner.choose_start(start, robot_radius, unknown)
    legs, order = planner.route(return_to_start)
    bound, ends_bound = planner.bound(order, start, return_to_start)
    return CoveragePlan(legs, order, planner.skipped, len(corridors), bound, float(robot_radius),
                        float(turn_radius), turns, (float(planner.start_xy[0]), float(planner.start_xy[1])),
                        bool(return_to_start), planner.notes, ends_bound)


class _Planner:
    """One plan's corridors, their end states and transitions (states ``2c + d``, see :mod:`.turns`)."""

    def __init__(self, m: MapSpace, corridors: list, R: float, turns: str, tolerance: float):
        self.m, self.R, self.turns = m, R, turns
        self.skipped: list = []
        self.notes: list = []
        self.lines, self.keys = [], []
        for c in corridors:
            xy = np.asarray(c["xy"], float)
            xy = xy[np.concatenate([[True], np.hypot(*np.diff(xy, axis=0).T) > 1e-9])]
            key = {"parcel": c.get("parcel"), "corridor": c.get("index")}
            line, reason = (None, "a corridor of zero length") if len(xy) < 2 else drive_line(m, xy, tolerance)
            if line is None:
                self.skipped.append(dict(key, reason=reason, drivable=False))
            else:
                self.lines.append(line)
                self.keys.append(key)
        self.reach = max(8.0 * R, 15.0)

    # ----------------------------------------------------------------- the start and the states
    def choose_start(self, start, robot_radius, unknown) -> None:
        """The start point and the free area the route runs in; corridors elsewhere are skipped."""
        m, lines = self.m, self.lines
        areas = np.array([m.label(ln[0]) for ln in lines], int)
        self.from_corridor = start is None and len(lines) > 0
        if start is not None:
            sx, sy = float(start[0]), float(start[1])
            if not m.inside((sx, sy)):
                raise NoPathError(f"start ({sx:g}, {sy:g}) lies outside the map")
            if not m.free[m.cell((sx, sy))]:
                raise NoPathError(f"start ({sx:g}, {sy:g}) is blocked for a {float(robot_radius):g} m robot (an "
                                  f"obstacle{'' if unknown == 'free' else ' or unknown cell'} within its radius)")
            area, self.start_xy = m.label((sx, sy)), np.array([sx, sy])
        elif lines:
            vals, counts = np.unique(areas, return_counts=True)
            area = int(vals[np.argmax(counts)])
            ends = [(float(np.hypot(ln[e][0] - m.ox, ln[e][1] - m.oy)), k, e) for k, ln in enumerate(lines)
                    for e in (0, -1) if areas[k] == area]
            _, k0, e0 = min(ends)
            self.start_xy = lines[k0][e0].copy()
        else:
            area, self.start_xy = 0, np.array([m.ox, m.oy], float)
        use = [k for k in range(len(lines)) if areas[k] == area]
        self.skipped += [dict(self.keys[k], reason="not reachable from the start (another free area of the map)",
                              drivable=True) for k in range(len(lines)) if areas[k] != area]
        self.lines = [lines[k] for k in use]
        self.keys = [self.keys[k] for k in use]
        self._states()

    def _states(self) -> None:
        n = len(self.lines)
        E, X = np.empty((2 * n, 3)), np.empty((2 * n, 3))
        for c, ln in enumerate(self.lines):
            E[2 * c] = end_pose(ln, False)
            X[2 * c] = end_pose(ln, True)
            E[2 * c + 1] = X[2 * c] + (0, 0, np.pi)
            X[2 * c + 1] = E[2 * c] + (0, 0, np.pi)
        E[:, 2], X[:, 2] = wrap(E[:, 2]), wrap(X[:, 2])
        self.E, self.X = E, X
        self.corr_len = np.array([polyline_length(ln) for ln in self.lines])
        run = np.array([runout(self.m, X[a], self.R) for a in range(2 * n)]).reshape(-1, 2)  # entry b: run[b ^ 1]
        self.T = Transitions(self.m, E, X, run, self.turns, self.R, self.reach)
        self.optimistic: dict = {}  # exit a -> [(curve length, entry b)] for entries within reach
        if n:
            from scipy.spatial import cKDTree

            tree = cKDTree(E[:, :2])
            length = self.T.curves.length
            for a in range(2 * n):
                lst = [(length(X[a], E[b]), b) for b in tree.query_ball_point(X[a, :2], self.reach)
                       if b // 2 != a // 2]
                self.optimistic[a] = sorted(lst)

    # ----------------------------------------------------------------- costs
    def estimates(self, states: np.ndarray) -> np.ndarray:
        """The order's costs between the states of a group: planned costs where known, else the curve's length
        (within reach), or the grid path's length (:meth:`.Transitions.transfer_estimates`), plus a sharp
        transfer's price where the curve is known to be blocked."""
        T = self.T
        k2 = len(states)
        G = T.transfer_estimates(states, states)
        M = G.copy()
        local = {int(s): i for i, s in enumerate(states)}
        penalty = SHARP_PENALTY_TURNS * math.pi * self.R
        for i, a in enumerate(states):
            for v, b in self.optimistic.get(int(a), ()):
                j = local.get(b)
                if j is None:
                    continue
                key = T.canonical(int(a), b)
                if key in T.legs:
                    c = T.legs[key][0]
                    M[i, j] = c if np.isfinite(c) else 1e9
                elif T.turn_blocked(int(a), b):
                    M[i, j] = G[i, j] + penalty
                else:
                    M[i, j] = v
        same = np.arange(k2)[:, None] // 2 == np.arange(k2)[None] // 2
        M[same] = np.inf
        return M

    def min_out(self) -> np.ndarray:
        """Per state (corridor end), a lower bound of the length of the cheapest transition out of it (the turn
        where one is free, else the transfer) to any other corridor: a best-first search over lower bounds of
        the candidates' lengths (the curve's; where the curve is blocked, the transfer's from the distance
        fields, :meth:`.Transitions.transfer_lower_bounds`), checking the turns it pops; it ends at the first
        planned turn or transfer bound it pops."""
        n = len(self.lines)
        out = np.full(2 * n, np.inf)
        if n < 2:
            return out
        for a in range(2 * n):
            out[a] = self._min_out(a)
        return out

    def _min_out(self, a: int) -> float:
        E, X, T = self.E, self.X, self.T
        heap = [(v, b, 0) for v, b in self.optimistic.get(a, ())]
        seen = {b for _, b, _ in heap}
        d = np.hypot(*(E[:, :2] - X[a, :2]).T)
        d[2 * (a // 2):2 * (a // 2) + 2] = np.inf
        far = [int(b) for b in np.argsort(d) if int(b) not in seen and np.isfinite(d[b])]
        cap = float(d[far[FAR_CANDIDATES]]) if len(far) > FAR_CANDIDATES else np.inf  # nothing else is nearer
        far = far[:FAR_CANDIDATES]
        near = sorted(seen)
        lb = dict(zip(near + far, T.transfer_lower_bounds(a, near + far))) if near or far else {}
        heap += [(float(lb[b]), b, 1) for b in far]
        heapq.heapify(heap)
        while heap:  # stage 0: the curve unchecked, 1: the transfer not planned, 2: planned
            v, b, stage = heapq.heappop(heap)
            if stage >= 1 or v >= cap:
                return min(v, cap)  # a planned way out, or a transfer's lower bound: none left is shorter
            got = T.true_cost(a, b, turn_only=True)
            if got is None:
                heapq.heappush(heap, (float(lb[b]), b, 1))
            elif got[1] is not None:
                heapq.heappush(heap, (got[1].length_m, b, 2))
        return cap

    # ----------------------------------------------------------------- the order
    def order_group(self, members: list, head_xy) -> list:
        """The states of one group's corridors in the order driven (see :mod:`.order`), ordered on estimates
        replaced by planned costs of the transitions the tour uses, round after round."""
        k = len(members)
        states = np.array([2 * c + d for c in members for d in (0, 1)])
        head = np.zeros(2 * k) if head_xy is None else np.hypot(*(self.E[states, :2] - head_xy).T)
        M = self.estimates(states)
        tour = None
        for _ in range(ROUNDS):
            if k == 1:
                local = [int(np.argmin(head))]
            elif k <= EXACT_MAX:
                local = exact_order(k, M, head)
            else:
                local = improve(tour if tour is not None else greedy_order(k, M, head), M, head)
            changed = False
            for sa, sb in zip(local[:-1], local[1:]):
                cost, _ = self.T.true_cost(int(states[sa]), int(states[sb]))
                cost = cost if np.isfinite(cost) else 1e9
                if not math.isclose(cost, M[sa, sb], rel_tol=1e-9, abs_tol=1e-9):
                    changed = True
                M[sa, sb] = M[sb ^ 1, sa ^ 1] = cost
            tour = local
            if not changed:
                break
        return [int(states[s]) for s in tour]

    def tours(self) -> tuple[list, int | None]:
        """Every group's (parcel's) tour, in the order driven, and the group the start lies in."""
        groups: dict = {}
        for c, key in enumerate(self.keys):
            groups.setdefault(key["parcel"], []).append(c)
        if not groups:
            return [], None
        near = int(np.argmin(np.hypot(*(self.E[:, :2] - self.start_xy).T)))
        first_parcel = self.keys[near // 2]["parcel"]
        names = list(groups)
        tours = [self.order_group(groups[g], self.start_xy if g == first_parcel else None) for g in names]
        first = names.index(first_parcel)
        entries = np.array([self.E[t[0], :2] for t in tours])
        exits = np.array([self.X[t[-1], :2] for t in tours])
        out = []
        for gs in chain_order(entries, exits, self.start_xy, first):
            t = tours[gs // 2]
            out.append(t if gs % 2 == 0 else [s ^ 1 for s in t[::-1]])
        return out, first

    # ----------------------------------------------------------------- the route
    def _corridor_leg(self, s) -> CoverageLeg:
        c, d = divmod(s, 2)
        ln = self.lines[c] if d == 0 else self.lines[c][::-1]
        return CoverageLeg("corridor", ln, wrap(headings(ln)), np.zeros(len(ln), bool), self.keys[c]["parcel"],
                           self.keys[c]["corridor"])

    def route(self, return_to_start: bool) -> tuple[list, list]:
        """The legs and the corridors driven (``parcel``, ``corridor``, ``direction``)."""
        self.outs = self.min_out()
        T = self.T
        for a, lst in self.optimistic.items():  # the cheapest few turns out of every exit: the tours mostly use those
            for _, b in lst[:PREFILL]:
                T.true_cost(a, b, turn_only=True)
        legs, order = [], []
        last = None
        for tour in self.tours()[0]:
            for i, s in enumerate(tour):
                if not legs and self.from_corridor and np.allclose(self.E[s, :2], self.start_xy):
                    pass  # the route starts at this corridor's entry
                else:
                    got = self._arrive(last, s, i == 0)
                    if got is None:
                        # even the bare grid path failed (A* over the whole map): another free area
                        why = "not reachable from the start (no grid path to it on the map)"
                        self.skipped += [dict(self.keys[x // 2], reason=why, drivable=True) for x in tour[i:]]
                        break
                    legs.append(got)
                legs.append(self._corridor_leg(s))
                order.append({"parcel": self.keys[s // 2]["parcel"], "corridor": self.keys[s // 2]["corridor"],
                              "direction": s % 2})
                last = s
        if return_to_start and legs:
            got = T.transfer(self.X[last], np.asarray(self.start_xy, float), T.run[last, 0])
            leg = None if got is None else got[1]
            if leg is not None and not self.m.exact(leg.xy):
                bare = self.m.path(self.X[last, :2], self.start_xy, thin=False)
                leg = None if bare is None else CoverageLeg("transfer", bare, wrap(headings(bare)),
                                                           np.zeros(len(bare), bool), sharp=True)
            if leg is None:
                self.notes.append("no way back to the start found on the map")
            else:
                legs.append(leg)
        return legs, order

    def _arrive(self, last, s, new_group: bool):
        """The leg into state s from the exit of state ``last`` (None: from the start point), or None."""
        T = self.T
        if last is None:
            got = T.transfer(np.asarray(self.start_xy, float), self.E[s], 0.0, T.run[s ^ 1, 0])
        elif new_group:
            got = T.join(last, s)
        else:
            got = T.true_cost(last, s)
        leg = None if got is None else got[1]
        # no turn or transfer with curves and run-outs (one may end on a blocked cell), or a sampled check passed
        # a corner the exact one does not: the unthinned grid path between the two points, heading jumps and all
        if leg is None or not self.m.exact(leg.xy):
            p = self.start_xy if last is None else self.X[last, :2]
            bare = self.m.path(p, self.E[s, :2], thin=False)
            leg = None if bare is None else CoverageLeg("transfer", bare, wrap(headings(bare)),
                                                       np.zeros(len(bare), bool), sharp=True)
        return leg

    def bound(self, order: list, start, return_to_start: bool) -> tuple[float, float]:
        """The lower bounds over the corridors driven (see :meth:`CoveragePlan.to_dict`): the issue's (every
        corridor but one left by its cheapest way out) and the ends bound (every corridor but two left at one
        end and entered at the other: half the cheapest ways out of both ends, each transition counted from
        both of its corridors)."""
        driven = {(o["parcel"], o["corridor"]) for o in order}
        covered = [c for c, k in enumerate(self.keys) if (k["parcel"], k["corridor"]) in driven]
        if not covered:
            return 0.0, 0.0
        base = float(self.corr_len[covered].sum())
        if start is not None:
            ends = np.concatenate([self.E[[2 * c for c in covered], :2], self.X[[2 * c for c in covered], :2]])
            base += float(np.hypot(*(ends - self.start_xy).T).min()) * (2 if return_to_start else 1)
        if len(covered) < 2:
            return base, base
        both = np.stack([self.outs[[2 * c for c in covered]], self.outs[[2 * c + 1 for c in covered]]], axis=1)
        if not np.isfinite(both).all():
            self.notes.append("some corridor ends have no feasible way out; the bounds leave them out")
        both = np.where(np.isfinite(both), both, 0.0)
        outs = np.sort(both.min(axis=1))[:-1]
        ends = (both.sum() - np.sort(both.max(axis=1))[-2:].sum()) / 2
        return base + float(outs.sum()), base + float(ends)
