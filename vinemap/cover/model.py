"""The results of a coverage plan (:class:`CoverageLeg`, :class:`CoveragePlan`), the closed sets of its
names, and the polyline helpers every part of the planner shares (map-frame metres)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["CoverageLeg", "CoveragePlan", "TURN_MODELS", "LEG_KINDS", "wrap", "polyline_length", "point_at",
           "resample", "headings", "off_line", "reverse_flags", "straight", "dedup"]

#: the curve models of the headland turns (a closed set)
TURN_MODELS = ("dubins", "reeds-shepp")
#: the kinds of leg of a coverage route
LEG_KINDS = ("corridor", "turn", "transfer")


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
        return polyline_length(self.xy)

    def reversed(self) -> "CoverageLeg":
        """The same leg driven the other way round (from its last point to its first)."""
        return CoverageLeg(self.kind, self.xy[::-1], wrap(self.heading[::-1] + np.pi), self.reverse[::-1],
                           self.parcel, self.corridor, sharp=self.sharp)


@dataclass(frozen=True)
class CoveragePlan:
    """A coverage route (:func:`vinemap.cover.coverage_plan`) and its figures.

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
    ends_bound_m: float | None = None

    @property
    def length_m(self) -> float:
        return float(sum(leg.length_m for leg in self.legs))

    @property
    def corridor_length_m(self) -> float:
        return float(sum(leg.length_m for leg in self.legs if leg.kind == "corridor"))

    @property
    def coverage(self) -> float:
        return len(self.order) / self.corridors_total if self.corridors_total else 0.0

    @property
    def drivable_coverage(self) -> float:
        """Covered share of the corridors a robot can drive at all (those not skipped for want of a way within
        the tolerance of their mid-line or a blocked end: the row stage's limit, not the order's)."""
        undrivable = sum(s.get("drivable") is False for s in self.skipped)
        n = self.corridors_total - undrivable
        return len(self.order) / n if n else 0.0

    def to_dict(self) -> dict:
        """The report: ``corridors`` (``total``, ``covered``, ``coverage``, ``drivable`` (corridors with a way
        for the robot) and ``drivable_coverage``, ``skipped`` with reasons), ``length_m``, ``corridor_length_m``,
        ``outside_share`` (share of the length outside corridors), ``lower_bound_m`` (the covered corridors'
        lengths, plus for every corridor but one the length of the cheapest feasible turn or transfer out of it
        to another covered corridor: the largest of those is left out, as for the last corridor of any order;
        plus the straight-line distance from the start to the nearest corridor end, and back with
        ``return_to_start``), ``ratio`` (length / bound), ``ends_bound_m`` and ``ends_ratio`` (a second valid
        bound, at least as tight where corridors are dead ends: every corridor but the first and the last is
        entered at one end and left at the other, and entering at an end is leaving it the other way, so
        the corridors' lengths plus half the sum over corridors of the cheapest ways out of both ends, less
        the larger end of two corridors; plus the start's straight line), leg counts by kind,
        ``sharp_transfers`` and the settings."""
        total = self.length_m
        kinds = {k: sum(leg.kind == k for leg in self.legs) for k in LEG_KINDS}
        lengths = {k: round(sum(leg.length_m for leg in self.legs if leg.kind == k), 3) for k in LEG_KINDS}
        undrivable = sum(s.get("drivable") is False for s in self.skipped)
        return {
            "corridors": {"total": self.corridors_total, "covered": len(self.order),
                          "coverage": round(self.coverage, 4), "drivable": self.corridors_total - undrivable,
                          "drivable_coverage": round(self.drivable_coverage, 4), "skipped": list(self.skipped)},
            "length_m": round(total, 3), "corridor_length_m": round(self.corridor_length_m, 3),
            "outside_share": round(1.0 - self.corridor_length_m / total, 4) if total > 0 else 0.0,
            "lower_bound_m": round(self.lower_bound_m, 3),
            "ratio": round(total / self.lower_bound_m, 4) if self.lower_bound_m > 0 else None,
            "ends_bound_m": None if self.ends_bound_m is None else round(self.ends_bound_m, 3),
            "ends_ratio": round(total / self.ends_bound_m, 4) if self.ends_bound_m else None,
            "legs": kinds, "leg_length_m": lengths,
            "sharp_transfers": sum(leg.sharp for leg in self.legs),
            "robot_radius_m": self.robot_radius, "turn_radius_m": self.turn_radius, "turns": self.turns,
            "start": [round(float(v), 3) for v in self.start], "return_to_start": self.return_to_start,
            "order": list(self.order), "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- polyline helpers
def wrap(a):
    """Angles wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def polyline_length(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum()) if len(xy) > 1 else 0.0


def point_at(xy: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` along a polyline (clipped to its ends)."""
    seg = np.hypot(*np.diff(xy, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = min(max(s, 0.0), cum[-1])
    k = min(int(np.searchsorted(cum, s, side="right")) - 1, len(seg) - 1)
    t = (s - cum[k]) / seg[k] if seg[k] > 0 else 0.0
    return xy[k] + t * (xy[k + 1] - xy[k])


def resample(xy: np.ndarray, step: float) -> np.ndarray:
    """A polyline resampled every ``step`` metres or less (its corners kept)."""
    if len(xy) < 2:
        return xy
    seg = np.hypot(*np.diff(xy, axis=0).T)
    n = np.maximum(1, np.ceil(seg / step)).astype(np.int64)
    k = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    return np.concatenate([xy[k] + frac[:, None] * (xy[k + 1] - xy[k]), xy[-1:]])


def headings(xy: np.ndarray) -> np.ndarray:
    """Direction of travel at each point of a polyline (the next segment's; the last point: the last one's)."""
    if len(xy) < 2:
        return np.zeros(len(xy))
    d = np.diff(xy, axis=0)
    h = np.arctan2(d[:, 1], d[:, 0])
    return np.concatenate([h, h[-1:]])


def off_line(p: np.ndarray, line: np.ndarray) -> float:
    """Largest distance of the points ``p`` (N, 2) to the polyline ``line`` (K, 2)."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18)[None], 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return float(np.hypot(*(p[:, None, :] - q).transpose(2, 0, 1)).min(axis=1).max())


def reverse_flags(poses: np.ndarray) -> np.ndarray:
    """True where the motion to the next pose runs against the yaw (driving backwards)."""
    d = np.diff(poses[:, :2], axis=0)
    back = (d[:, 0] * np.cos(poses[:-1, 2]) + d[:, 1] * np.sin(poses[:-1, 2])) < -1e-9
    return np.concatenate([back, back[-1:]]) if len(back) else np.zeros(len(poses), bool)


def straight(p, e: float):
    """Poses from pose p straight along its heading for e metres (2 points), and the end pose."""
    q = np.array([p[0] + e * math.cos(p[2]), p[1] + e * math.sin(p[2]), p[2]])
    return np.stack([np.asarray(p, float), q]), q


def dedup(xy: np.ndarray) -> np.ndarray:
    """Indices of the points of a polyline that differ from the one before (the first always)."""
    return np.concatenate([[True], np.hypot(*np.diff(np.asarray(xy)[:, :2], axis=0).T) > 1e-9])
