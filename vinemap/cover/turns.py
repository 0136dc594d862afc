"""The transitions between corridors: headland turns (OMPL's Dubins or Reeds–Shepp curves, with straight
run-outs where the bare curve hits the rows) and transfers (a grid path with a curve onto and off it).

States are ``2c + d`` for corridor ``c`` driven forwards (``d = 0``) or backwards; ``X[a]`` is the pose where
state ``a`` leaves its corridor, ``E[b]`` where state ``b`` enters its corridor, and the transition ``a -> b``
driven backwards is ``b ^ 1 -> a ^ 1``: one plan serves both (:meth:`Transitions.canonical`).
"""

from __future__ import annotations

import math

import numpy as np

from .model import CoverageLeg, dedup, headings, polyline_length, resample, reverse_flags, straight, wrap
from .space import MapSpace

__all__ = ["Curves", "Transitions", "SHARP_PENALTY_TURNS"]

#: a transfer with a heading jump (no curve onto or off its grid path) costs this many extra U-turns (pi R
#: each) in the order's costs (not in the route's length or its bound), so orders take it last
SHARP_PENALTY_TURNS = 4.0
#: spacing of the poses taken from OMPL along a curve, in cells (the checks resample the polyline finer)
CURVE_STEP_CELLS = 0.6
#: transfers shorter than this many turn reaches come from one distance field per run-out point (else A*)
FIELD_REACH = 2.0
#: the order's guess of a transfer its distance field does not reach, plus the straight line (metres)
UNREACHED_M = 1000.0
#: the most an 8-connected grid path exceeds the shortest path between its ends: 1 / cos(22.5 degrees)
OCTILE_EXCESS = 1.0 / math.cos(math.pi / 8)


class Curves:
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
        interpolate, s = self.space.interpolate, self.s
        for i in range(1, n - 1):
            interpolate(self.a, self.b, i / (n - 1), s)
            out[i] = s.getX(), s.getY(), s.getYaw()
        out[0], out[-1] = p, q
        return out, length


def _leg(kind: str, poses: np.ndarray, sharp: bool = False) -> CoverageLeg:
    poses = poses[dedup(poses)]
    return CoverageLeg(kind, poses[:, :2], wrap(poses[:, 2]), reverse_flags(poses), sharp=sharp)


class Transitions:
    """Turns and transfers between the corridor ends of one plan, planned on demand and cached."""

    def __init__(self, m: MapSpace, E: np.ndarray, X: np.ndarray, run: np.ndarray, turns: str, R: float,
                 reach: float):
        self.m, self.E, self.X, self.run, self.R, self.reach = m, E, X, run, R, reach
        step = CURVE_STEP_CELLS * m.res
        self.curves = Curves(turns, R, step)
        # with reversing allowed, the forward curves are turns too (the shortest Reeds-Shepp curve may be
        # blocked where a forward loop is free)
        self.forward = Curves("dubins", R, step) if turns == "reeds-shepp" else None
        self.turn_cache: dict = {}  # canonical (a, b) -> (curve length, turn leg or None where blocked)
        self.legs: dict = {}  # canonical (a, b) -> (cost, leg)
        self.planned = 0

    @staticmethod
    def canonical(a, b):
        return min((a, b), (b ^ 1, a ^ 1))

    # ----------------------------------------------------------------- turns
    def _variants(self, ka, kb) -> list:
        """(curves, run-out, run-in) to try, shortest first in spirit: the bare curve, the run-outs until clear
        of the rows, and both ends level with each other out of the rows."""
        X, E, run, R = self.X, self.E, self.run, self.R
        ra, rb = run[ka, 0], run[kb ^ 1, 0]
        la, lb = run[ka, 1], run[kb ^ 1, 1]
        u = np.array([math.cos(X[ka, 2]), math.sin(X[ka, 2])])
        sa, sb = float(X[ka, :2] @ u), float(E[kb, :2] @ u)
        top = max(sa + ra, sb + rb)  # both ends out of the rows, level with each other across them
        variants = [(0.0, 0.0), (ra, rb)] + [(top + x - sa, top + x - sb) for x in (0.0, 0.5 * R, R, 2 * R)]
        variants = list(dict.fromkeys((round(ea, 3), round(eb, 3)) for ea, eb in variants
                                      if 0 <= ea <= la + 1e-9 and 0 <= eb <= lb + 1e-9))
        tries = [(self.curves, ea, eb) for ea, eb in variants]
        if self.forward is not None:
            tries.insert(1, (self.forward, 0.0, 0.0))
        return tries

    def turn(self, key):
        """The turn from the exit of state ka to the entry of kb: the shortest free one of the variants;
        (curve length, leg or None)."""
        if key in self.turn_cache:
            return self.turn_cache[key]
        ka, kb = key
        best, length0 = None, None
        for space, ea, eb in self._variants(ka, kb):
            out, p = straight(self.X[ka], ea)
            back, q = straight(self.E[kb] + (0, 0, np.pi), eb)
            q = q - (0, 0, np.pi)
            if best is not None and space.length(p, q) + ea + eb >= best[0]:
                continue
            poses, length = space.curve(p, q)
            length0 = length if length0 is None else length0
            if ea or eb:
                poses = np.concatenate([out[:1], poses, back[::-1][1:] - (0, 0, np.pi)])
            if eb:
                poses[-1, 2] = self.E[kb, 2]
            if self.m.free_along(poses[:, :2]):
                best = (length + ea + eb, poses)
                if ea == 0 and eb == 0 and space is self.curves:
                    break  # the curve alone: the shortest there is
        if best is None:
            got = (length0, None)
        else:
            leg = _leg("turn", best[1])
            got = (leg.length_m, leg)  # the polyline's length, as the route is measured
        self.turn_cache[key] = got
        return got

    def runout_point(self, a) -> np.ndarray:
        """Where a transfer out of state a leaves its straight run-out (map frame)."""
        return straight(self.X[a], self.run[a, 0])[1][:2]

    def runin_point(self, b) -> np.ndarray:
        """Where a transfer into state b starts its straight run-in."""
        return straight(self.E[b] + (0, 0, np.pi), self.run[b ^ 1, 0])[1][:2]

    def transfer_estimates(self, exits, entries) -> np.ndarray:
        """Lengths of the grid paths from the run-out points of ``exits`` to the run-in points of ``entries``
        (run-outs and run-ins included), from one distance field per exit; beyond a field's reach,
        ``UNREACHED_M`` plus the straight line (orders avoid what they do not know until it is planned)."""
        m = self.m
        limit = FIELD_REACH * self.reach
        cells = np.array([m.cell(self.runin_point(b)) for b in entries]).reshape(-1, 2)
        ins = self.run[np.asarray(entries, int) ^ 1, 0]
        out = np.empty((len(exits), len(entries)))
        for i, a in enumerate(exits):
            p = self.runout_point(a)
            g = m.field(p, limit).distance(cells) * m.res
            d = np.hypot(*(self.E[entries, :2] - self.X[a, :2]).T)
            out[i] = np.where(np.isfinite(g), g + self.run[a, 0] + ins, UNREACHED_M + d)
        return out

    def transfer_lower_bounds(self, a: int, entries) -> np.ndarray:
        """Lower bounds of the lengths of the transfers from the exit of state a to the entries of ``entries``:
        the straight line, or the grid distance between the run-out and run-in points where its distance field
        reaches (an 8-connected grid path is at most OCTILE_EXCESS longer than the shortest free path, plus a
        cell at each end; less the run-out and the run-in, which a bare transfer does not drive), else the
        field's reach in the same terms."""
        m = self.m
        entries = np.asarray(entries, int)
        limit = FIELD_REACH * self.reach
        cells = np.array([m.cell(self.runin_point(b)) for b in entries]).reshape(-1, 2)
        g = m.field(self.runout_point(a), limit).distance(cells) * m.res
        g = np.where(np.isfinite(g), g, limit)
        d = np.hypot(*(self.E[entries, :2] - self.X[a, :2]).T)
        slack = 2 * m.res + self.run[a, 0] + self.run[entries ^ 1, 0]
        return np.maximum(d, g / OCTILE_EXCESS - slack)

    def turn_blocked(self, a, b) -> bool:
        known = self.turn_cache.get(self.canonical(a, b))
        return known is not None and known[1] is None

    # ----------------------------------------------------------------- transfers
    def _fit(self, pose, path, seg, total, at_start: bool, lo: int = 0):
        """A curve from ``pose`` onto the grid path (``at_start``) or off it onto ``pose``: (poses, index of the
        path point it joins) or (None, end index)."""
        R = self.R
        for s in (2 * R, 4 * R):
            if s != 2 * R and s > total * 0.5:
                break
            at = min(s, total) if at_start else max(total - s, 0.0)
            i = min(int(np.searchsorted(seg, at)), len(path) - 1)
            i = max(i, lo)
            h = math.atan2(*(path[min(i + 4, len(path) - 1)] - path[max(i - 4, 0)])[::-1])
            mid = (path[i][0], path[i][1], h)
            poses, _ = self.curves.curve(pose, mid) if at_start else self.curves.curve(mid, pose)
            if self.m.free_along(poses[:, :2]):
                return poses, i
        return None, (0 if at_start else len(path) - 1)

    def transfer(self, p, q, run_p=0.0, run_q=0.0):
        """A grid-path transfer from pose p to pose q (either may be a bare point: no heading to match), with a
        curve onto and off the path where one fits, after a straight run-out of ``run_p`` metres from p and
        before a run-in of ``run_q`` to q; (cost, leg) or None."""
        self.planned += 1
        p0, q0 = np.asarray(p, float), np.asarray(q, float)
        p = straight(p0, run_p)[1] if len(p0) == 3 and run_p > 0 else p0
        q = straight(q0 + (0, 0, np.pi), run_q)[1] - (0, 0, np.pi) if len(q0) == 3 and run_q > 0 else q0
        d = float(np.hypot(*(p[:2] - q[:2])))
        near = d < FIELD_REACH * self.reach
        path = self.m.path(p[:2], q[:2], self.m.field(p[:2], FIELD_REACH * self.reach) if near else None)
        if path is None:
            return None
        path = resample(path, 0.25)
        total = polyline_length(path)
        seg = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
        head, i0 = self._fit(p, path, seg, total, True) if len(p) == 3 and total > 0 else (None, 0)
        tail, i1 = self._fit(q, path, seg, total, False, i0) if len(q) == 3 and total > 0 else (None, len(path) - 1)
        sharp = (len(p) == 3 and head is None) or (len(q) == 3 and tail is None)
        parts = [] if head is None else [head]
        mid = path[i0:i1 + 1]
        if len(mid) > 1:
            parts.append(np.column_stack([mid, headings(mid)]))
        if tail is not None:
            parts.append(tail)
        if not parts:
            parts = [np.column_stack([path, headings(path)])]
        if len(p0) == 3 and run_p > 0:
            parts.insert(0, p0[None])
        if len(q0) == 3 and run_q > 0:
            parts.append(q0[None])
        leg = _leg("transfer", np.concatenate(parts), sharp)
        if not self.m.free_along(leg.xy):  # a curve or run-out clipped a corner: the bare path, heading jumps
            bare = self.m.path(p0[:2], q0[:2])
            if bare is None or not self.m.free_along(bare):
                return None
            leg = CoverageLeg("transfer", bare, wrap(headings(bare)), np.zeros(len(bare), bool), sharp=True)
        return leg.length_m + (SHARP_PENALTY_TURNS * math.pi * self.R if leg.sharp else 0.0), leg

    # ----------------------------------------------------------------- the costs the order uses
    def true_cost(self, a, b, turn_only=False):
        """(cost, leg) of the transition from the exit of state a to the entry of state b (inf, None if none);
        with ``turn_only``, None when the curve is blocked and the transfer is not known yet."""
        key = self.canonical(a, b)
        if key not in self.legs:
            ka, kb = key
            got = None
            if np.hypot(*(self.X[ka, :2] - self.E[kb, :2])) <= self.reach:
                length, leg = self.turn(key)
                got = None if leg is None else (length, leg)
            if got is None:
                if turn_only:
                    return None
                got = self.transfer(self.X[ka], self.E[kb], self.run[ka, 0], self.run[kb ^ 1, 0]) or (np.inf, None)
            self.legs[key] = got
        cost, leg = self.legs[key]
        if leg is not None and key != (a, b):  # driven the other way round
            leg = leg.reversed()
        return cost, leg

    def join(self, a, b):
        """From the exit of state a to the entry of state b across parcels: a curve where one is free and near,
        else a transfer."""
        p, q = self.X[a], self.E[b]
        if np.hypot(*(p[:2] - q[:2])) <= self.reach:
            poses, length = self.curves.curve(p, q)
            if self.m.free_along(poses[:, :2]):
                return length, _leg("turn", poses)
        return self.transfer(p, q, self.run[a, 0], self.run[b ^ 1, 0])
