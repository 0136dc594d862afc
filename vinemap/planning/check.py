"""Every check of a map, on one inflated copy of it: :func:`check_navigability` and its report.

The pair check (A* and OMPL agree on random queries, and both find no path between components), then
each further requirement asked for: the share of the largest free component, waypoints, the corridors of a
row map and its route graph.  The map is inflated by the robot radius once, and every check plans on that
copy.  The report (:class:`CheckReport`) prints as text (``summary``) or JSON values (``to_dict``), as
``vinemap check`` shows it.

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

Deterministic for a given seed: cells are drawn with
``numpy.random.default_rng(seed)`` and every OMPL run gets a seed drawn
from the same generator (a fixed number per query, whatever the
outcomes).  Time-budgeted optimising planners (``rrtstar``, ``bitstar``,
``prmstar``) are only as repeatable as the machine's speed.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..errors import NoPathError, UsageError
from ..grid import cell_to_xy, check_grid, check_origin, check_positive, metres_text, rc_text, xy_to_cell
from ..routes import check_route
from .corridors import corridor_check
from .ompl import check_time, ompl_path
from .plan import PLANNERS
from .search import GridGraph, check_unknown, free_components, free_space, grid_path_length, validate_path

__all__ = ["PairCheck", "CheckReport", "check_navigability", "waypoint_check"]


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
        One line per failed requirement; empty when :attr:`ok`.  The pair check's come first
        (:attr:`n_pair_failures` of them), then those of the map's other requirements.
    min_largest_share : float
        Smallest share of free space its largest component had to hold.
    waypoints : list of dict or None
        With waypoints: one dict per waypoint (:func:`waypoint_check`).
    corridors : list of dict or None
        With corridors: one dict per corridor (:func:`~vinemap.planning.corridors.corridor_check`).
    min_passable, corridor_factor : float
        The corridor rules.
    route : dict or None
        With a route graph: :func:`vinemap.routes.check_route`'s report, its file as ``path``; with a coverage
        route: :func:`vinemap.cover.check.check_coverage_route`'s, with ``kind: "coverage"``.
    sources : dict
        Names of the inputs for the report (``map``, ``waypoints``, ``rows``, ``route``: file names).
    n_pair_failures : int or None
        How many of :attr:`failures` the pair check gave (None: all).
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
    min_largest_share: float = 0.0
    waypoints: list | None = None
    corridors: list | None = None
    min_passable: float = 0.9
    corridor_factor: float = 1.15
    route: dict | None = None
    sources: dict = field(default_factory=dict)
    n_pair_failures: int | None = None

    @property
    def ok(self) -> bool:
        """True when every requirement held."""
        return not self.failures

    @property
    def largest_share(self) -> float:
        """Share of the free cells (after inflation) in the largest component (0 without free space)."""
        sizes = self.component_sizes
        return float(sizes[0] / sizes.sum()) if len(sizes) else 0.0

    def summary(self) -> str:
        """Multi-line human-readable report: the map, the pair check, each further check, the result."""
        lines = [f"map: {self.sources['map']}"] if "map" in self.sources else []
        lines += self._pair_lines()
        if self.waypoints is not None:
            lines += self._waypoint_lines()
        if self.corridors is not None:
            lines += self._corridor_lines()
        if self.route is not None:
            lines += self._route_lines()
        lines.append("result: " + ("OK" if self.ok else f"FAILED ({len(self.failures)} problem(s))"))
        return "\n".join(lines)

    def _pair_lines(self) -> list[str]:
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
        for f in self.failures[:self.n_pair_failures]:
            lines.append(f"FAIL: {f}")
        return lines

    def _waypoint_lines(self) -> list[str]:
        n_ok = sum(s["ok"] for s in self.waypoints)
        lines = [f"{_named('waypoints', self.sources.get('waypoints'))}: {n_ok}/{len(self.waypoints)} free and "
                 f"reachable from waypoint 1"]
        for s in self.waypoints:
            if not s["ok"]:
                lines.append(f"  waypoint {s['index']} ({metres_text(s['x'])}, {metres_text(s['y'])}) m: "
                             f"{s['reason']}")
        return lines

    def _corridor_lines(self) -> list[str]:
        results = self.corridors
        n_ok = sum(r["passable"] for r in results)
        n_in = sum(r["entered"] for r in results)
        share = n_ok / len(results) if results else 0.0
        share_in = n_in / len(results) if results else 0.0
        lines = [f"{_named('corridors', self.sources.get('rows'))}: {n_ok}/{len(results)} passable ({share:.1%}), "
                 f"{n_in}/{len(results)} entered ({share_in:.1%}: both ends in the largest free area) for a "
                 f"{self.robot_radius:g} m robot, path <= {self.corridor_factor:g} x mid-line"]
        for r in [r for r in results if not r["passable"]][:10]:
            lines.append(f"  parcel {r['parcel']} corridor {r['index']} ({r['length_m']:.1f} m): {r['reason']}")
        for r in [r for r in results if r["passable"] and not r["entered"]][:10]:
            lines.append(f"  parcel {r['parcel']} corridor {r['index']} ({r['length_m']:.1f} m): passable, but "
                         f"{r['entry_reason']}")
        return lines

    def _route_lines(self) -> list[str]:
        r = self.route
        off = r["off_corridor"]
        if r.get("kind") == "coverage":
            return [f"{_named('coverage route', r.get('path'))}: {r['legs']} legs; {len(r['blocked_legs'])} leg(s) "
                    f"not free for a {self.robot_radius:g} m robot, {len(r['broken_chain'])} not chained to the leg "
                    f"before" + ("" if off is None else f", {len(off)} corridor leg(s) off their mid-line")]
        return [f"{_named('route graph', r.get('path'))}: {r['nodes']} nodes, {r['edges']} edges, "
                f"{len(r['pieces'])} piece(s); {len(r['blocked_edges'])} edge(s) not free for a "
                f"{self.robot_radius:g} m robot"
                + ("" if off is None else f", {len(off)} corridor edge(s) off their mid-line")]

    def to_dict(self) -> dict:
        """The report as plain JSON values (``vinemap check --json`` prints it)."""
        h, w = self.shape
        sizes = self.component_sizes
        doc = {"map": str(self.sources["map"])} if "map" in self.sources else {}
        doc.update({
            "ok": self.ok, "failures": list(self.failures),
            "width": w, "height": h, "resolution": self.resolution, "robot_radius": self.robot_radius,
            "unknown": self.unknown,
            "shares": {"free": self.free_share, "occupied": self.occupied_share, "unknown": self.unknown_share,
                       "free_after_inflation": self.inflated_free_share},
            "components": {"count": int(len(sizes)), "largest_cells": int(sizes[0]) if len(sizes) else 0,
                           "largest_share": self.largest_share, "sizes": [int(s) for s in sizes[:20]]},
            "pairs": [{"kind": p.kind, "start_cell": list(p.start_cell), "goal_cell": list(p.goal_cell),
                       "length_m": p.length_m, "time_s": p.time_s, "ok": p.ok} for p in self.pairs],
            "waypoints": self.waypoints,
            "route": self.route,
            "corridors": None if self.corridors is None else {
                "passable": sum(r["passable"] for r in self.corridors),
                "entered": sum(r["entered"] for r in self.corridors),
                "count": len(self.corridors), "results": self.corridors},
        })
        return doc


def _named(what: str, source) -> str:
    """``what (source)``, or ``what`` without a source."""
    return what if source is None else f"{what} ({source})"


def check_navigability(grid, *, resolution: float, origin, robot_radius: float = 0.0, pairs: int = 10,
                       seed: int = 0, unknown: str = "obstacle", length_factor: float = 1.5,
                       planners: Sequence[str] = ("astar", "rrtconnect"), time_limit: float = 1.0,
                       attempts: int = 5, cross_pairs: int | None = None,
                       cross_time_limit: float = 0.1, progress=None, waypoints=None,
                       corridors: list[dict] | None = None, route: dict | None = None,
                       route_corridors: list[dict] | None = None, min_largest_share: float = 0.0,
                       min_passable: float = 0.9, corridor_factor: float = 1.15,
                       sources: dict | None = None) -> CheckReport:
    """Check that a robot can plan on a map, with A* and OMPL agreeing, and that the map meets its
    further requirements; every check plans on the map inflated once.

    1. Shares of free / occupied / unknown cells and the connected components
       of inflated free space (:func:`~vinemap.planning.search.free_components`).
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
       result); OMPL gets one run of *cross_time_limit* seconds and must
       find no exact solution.
    4. Each further requirement asked for: the largest component holds at
       least *min_largest_share* (in [0, 1]) of the free space; all
       *waypoints* ((K, 2) map-frame points) are free and reachable from the
       first (:func:`waypoint_check`); at least *min_passable* of the
       *corridors* (mid-lines as :func:`vinemap.io.vector.read_corridors`
       gives them, in the map frame) are passable within *corridor_factor*
       of their length, and as many entered
       (:func:`~vinemap.planning.corridors.corridor_check`); the *route*
       graph (or coverage route) is sound, its corridor edges on *route_corridors*
       (default *corridors*; :func:`vinemap.routes.check_route`, :mod:`vinemap.cover.check`).

    The module docstring says why ``length_factor = 1.5`` and the retries,
    and how the check is deterministic for a given *seed*.

    Parameters
    ----------
    grid : (H, W) int array
    resolution : float
        Metres per cell.
    origin : (x, y) or (x, y, 0)
    robot_radius : float
        Metres.
    pairs, cross_pairs : int
        Connected queries (``>= 0``), disconnected ones (default *pairs*).
    seed : int
    unknown : {'obstacle', 'free'}
    length_factor : float
        Largest allowed OMPL / A* length ratio, ``>= 1``.
    planners : sequence of str
        Must include ``'astar'`` (the reference length); the others are OMPL
        planner names.
    time_limit, cross_time_limit : float
        OMPL budget per run of a connected query, and per disconnected query (s).
    attempts : int
        Most OMPL runs per connected query and planner, ``>= 1``.
    progress : callable, optional
        ``progress(done, total)`` after every query (pairs, then cross pairs).
    sources : dict, optional
        File names for the report (``map``, ``waypoints``, ``rows``, ``route``).

    Returns
    -------
    CheckReport
        ``ok``, ``failures``, ``summary()`` and ``to_dict()``.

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
    grid = check_grid(grid, trinary=False)
    res = check_positive("resolution", resolution)
    radius = check_positive("robot_radius", robot_radius, allow_zero=True)
    check_unknown(unknown)
    check_origin(origin)
    opts = _pair_options(planners, pairs, cross_pairs, attempts, length_factor, time_limit, cross_time_limit)
    more = _map_options(waypoints, corridors, route, route_corridors, min_largest_share, min_passable,
                        corridor_factor, sources)

    free = free_space(grid, robot_radius=radius, resolution=res, unknown=unknown)  # the one inflation
    labels, sizes = free_components(free)
    report = _new_report(grid, free, sizes, res, radius, unknown, opts, more)
    _pair_check(report, free, labels, origin=origin, seed=seed, opts=opts, progress=progress)
    _map_requirements(report, grid, free, labels, origin=origin, **more)
    return report


def _pair_check(report: CheckReport, free, labels, *, origin, seed, opts: dict, progress) -> None:
    """The random queries, unless the robot has no room to move."""
    sizes = report.component_sizes
    if len(sizes) == 0:
        report.failures.append("no free cell after inflation: the robot cannot be placed anywhere "
                               f"(robot radius {report.robot_radius:g} m, unknown cells as {report.unknown}).")
    elif sizes[0] < 2:  # whatever --pairs: a robot that cannot move has no map to plan on
        report.failures.append("the largest free-space component has a single cell: nowhere to go.")
    else:
        _Queries(report, free, labels, origin=origin, seed=seed, **opts).run(progress)
    report.n_pair_failures = len(report.failures)


def _new_report(grid, free, sizes, res: float, radius: float, unknown: str, opts: dict, more: dict) -> CheckReport:
    """The report of a check before any query: the map's shares and components, and the rules."""
    n = grid.size
    return CheckReport(
        shape=grid.shape, resolution=res, robot_radius=radius, unknown=unknown,
        free_share=float(np.count_nonzero(grid == 0)) / n,
        occupied_share=float(np.count_nonzero(grid > 0)) / n,
        unknown_share=float(np.count_nonzero(grid < 0)) / n,
        inflated_free_share=float(np.count_nonzero(free)) / n,
        component_sizes=sizes, pairs=[], length_factor=opts["factor"], planners=opts["planners"],
        attempts=int(opts["attempts"]), min_largest_share=more["min_largest_share"],
        min_passable=more["min_passable"], corridor_factor=more["corridor_factor"], sources=more["sources"])


def _pair_options(planners, pairs, cross_pairs, attempts, length_factor, time_limit, cross_time_limit) -> dict:
    """The pair check's options, checked (UsageError naming the bad one)."""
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
    return {"planners": planners, "pairs": pairs, "cross_pairs": cross_pairs, "attempts": attempts,
            "factor": factor, "time_limit": check_time("time_limit", time_limit),
            "cross_time_limit": check_positive("cross_time_limit", cross_time_limit)}


def _share(name: str, value, *, lo: float, hi: float | None) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = math.nan
    if not (math.isfinite(v) and v >= lo and (hi is None or v <= hi)):
        rule = f"in [{lo:g}, {hi:g}]" if hi is not None else f">= {lo:g}"
        raise UsageError(f"{name} == {value!r}, must be a finite number {rule}.")
    return v


def _map_options(waypoints, corridors, route, route_corridors, min_largest_share, min_passable, corridor_factor,
                 sources) -> dict:
    """The further checks' inputs and rules, checked (UsageError naming the bad one)."""
    if waypoints is not None:
        waypoints = np.asarray(waypoints, float)
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or len(waypoints) == 0:
            raise UsageError(f"waypoints must be a (K, 2) array of map-frame points with K >= 1, not shape "
                             f"{waypoints.shape}.")
        if not np.isfinite(waypoints).all():
            raise UsageError("waypoints hold NaN or infinite coordinates.")
    if route is not None and not isinstance(route, dict):
        raise UsageError(f"route must be a GeoJSON document (a dict), not {type(route).__name__}.")
    return {"waypoints": waypoints, "corridors": corridors, "route": route,
            "route_corridors": corridors if route_corridors is None else route_corridors,
            "min_largest_share": _share("min_largest_share", min_largest_share, lo=0, hi=1),
            "min_passable": _share("min_passable", min_passable, lo=0, hi=1),
            "corridor_factor": _share("corridor_factor", corridor_factor, lo=1, hi=None),
            "sources": dict(sources or {})}


class _Queries:
    """The random start/goal queries of :func:`check_navigability` on one inflated map."""

    def __init__(self, report: CheckReport, free, labels, *, origin, seed, planners, pairs, cross_pairs,
                 attempts, factor, time_limit, cross_time_limit):
        self.report, self.free, self.origin = report, free, origin
        self.res = report.resolution
        self.sizes = report.component_sizes
        self.rng = np.random.default_rng(seed)
        self.ompl_names = [p for p in planners if p != "astar"]
        self.graph = GridGraph(free)
        self.w = free.shape[1]
        self.flat_labels = labels.ravel()
        self.largest = np.flatnonzero(self.flat_labels == 1)
        self.pairs, self.cross_pairs, self.attempts = pairs, cross_pairs, attempts
        self.factor, self.time_limit, self.cross_time_limit = factor, time_limit, cross_time_limit

    def cell(self, i) -> tuple[int, int]:
        return int(i) // self.w, int(i) % self.w

    def describe(self, kind: str, k: int, s, g) -> str:
        (xs, xg), (ys, yg) = cell_to_xy([s[0], g[0]], [s[1], g[1]], resolution=self.res, origin=self.origin,
                                        shape=self.free.shape)
        return (f"{kind} {k} from ({metres_text(xs)}, {metres_text(ys)}) m ({rc_text(s)}) "
                f"to ({metres_text(xg)}, {metres_text(yg)}) m ({rc_text(g)})")

    def run(self, progress) -> None:
        """The connected pairs, then (with several components) the cross pairs."""
        n_queries = self.pairs + (self.cross_pairs if len(self.sizes) > 1 else 0)
        for k in range(self.pairs):
            self.report.pairs.append(self.connected(k))
            if progress is not None:
                progress(k + 1, n_queries)
        if len(self.sizes) > 1:
            flooded: set[int] = set()
            for k in range(self.cross_pairs):
                self.report.pairs.append(self.cross(k, flooded))
                if progress is not None:
                    progress(self.pairs + k + 1, n_queries)

    def connected(self, k: int) -> PairCheck:
        """Query k in the largest component: A* finds a validated path, each OMPL planner one as short."""
        rng, res, failures = self.rng, self.res, self.report.failures
        a, b = rng.choice(self.largest, size=2, replace=False)
        s, g = self.cell(a), self.cell(b)
        seeds = rng.integers(0, 2**31 - 1, size=(len(self.ompl_names), self.attempts))
        where = self.describe("pair", k, s, g)
        lengths: dict = {}
        times: dict = {}
        ok = True
        t0 = time.perf_counter()
        flat, _ = self.graph.search(s, g)
        times["astar"] = time.perf_counter() - t0
        lengths["astar"] = None
        if flat is None:
            failures.append(f"{where}: astar found no path inside one connected component.")
            ok = False
        else:
            cells = np.column_stack(np.divmod(np.asarray(flat, np.int64), self.w))
            try:
                validate_path(self.free, cells)
                lengths["astar"] = grid_path_length(cells) * res
            except NoPathError as exc:  # pragma: no cover - A* paths are valid by construction
                failures.append(f"{where}: astar path failed validation: {exc}")
                ok = False
        for m, name in enumerate(self.ompl_names):
            ok &= self.ompl_runs(name, s, g, seeds[m], where, lengths, times)
        return PairCheck("connected", s, g, lengths, times, ok)

    def ompl_runs(self, name: str, s, g, seeds, where: str, lengths: dict, times: dict) -> bool:
        """Up to ``attempts`` seeded runs of one OMPL planner on a connected query; the shortest path counts."""
        res, factor, time_limit = self.res, self.factor, self.time_limit
        ref = lengths["astar"]
        best, last_error, spent = None, None, 0.0
        for run in range(self.attempts):
            try:
                _, stats = ompl_path(self.free, s, g, planner=name, time_limit=time_limit,
                                     seed=int(seeds[run]), resolution=res)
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
            self.report.failures.append(f"{where}: {name} found no path in {runs}: {last_error}")
            return False
        lengths[name] = best.length_cells * res
        if ref is not None and lengths[name] > factor * ref + 1e-9:
            self.report.failures.append(f"{where}: {name} path {lengths[name]:.3f} m (best of {runs}) is longer "
                                        f"than {factor:g} x the A* path {ref:.3f} m.")
            return False
        return True

    def cross(self, k: int, flooded: set) -> PairCheck:
        """Query k from the largest component to another: every planner must find no path."""
        rng, res, sizes, failures = self.rng, self.res, self.sizes, self.report.failures
        other = int(rng.integers(2, len(sizes) + 1))
        s = self.cell(rng.choice(self.largest))
        g = self.cell(rng.choice(np.flatnonzero(self.flat_labels == other)))
        seeds = rng.integers(0, 2**31 - 1, size=len(self.ompl_names))
        where = self.describe("cross pair", k, s, g) + f" in a component of {int(sizes[other - 1])} cells"
        lengths, times, ok = {}, {}, True
        if other in flooded:  # that component was searched exhaustively already
            flat, times["astar"] = None, 0.0
        else:
            t0 = time.perf_counter()
            flat, _ = self.graph.search(g, s)  # from the other component: floods only that one
            times["astar"] = time.perf_counter() - t0
            if flat is None:
                flooded.add(other)
        lengths["astar"] = None
        if flat is not None:  # pragma: no cover - would be a bug in the components
            lengths["astar"] = grid_path_length(np.column_stack(np.divmod(np.asarray(flat), self.w))) * res
            failures.append(f"{where}: astar found a path between different components.")
            ok = False
        for m, name in enumerate(self.ompl_names):
            try:
                _, stats = ompl_path(self.free, s, g, planner=name, time_limit=self.cross_time_limit,
                                     seed=int(seeds[m]), resolution=res)
            except NoPathError:
                lengths[name] = None
                times[name] = self.cross_time_limit
                continue
            lengths[name] = stats.length_cells * res
            times[name] = stats.time_s
            failures.append(f"{where}: {name} found a {lengths[name]:.3f} m path between different components.")
            ok = False
        return PairCheck("disconnected", s, g, lengths, times, ok)


# --------------------------------------------------------------------------- #
# the map's further requirements
# --------------------------------------------------------------------------- #
def _map_requirements(report: CheckReport, grid, free, labels, *, origin, waypoints, corridors, route,
                      route_corridors, min_largest_share, min_passable, corridor_factor, sources) -> None:
    """Share of the largest component, waypoints, corridors and the route graph, on the inflated map."""
    failures = report.failures
    res, radius, unknown = report.resolution, report.robot_radius, report.unknown
    if report.largest_share < min_largest_share:
        failures.append(f"the largest free component holds {report.largest_share:.1%} of the free space, under "
                        f"--min-largest-share {min_largest_share:.0%}")
    if waypoints is not None:
        report.waypoints = _waypoint_entries(free, labels, waypoints, resolution=res, origin=origin,
                                             robot_radius=radius, unknown=unknown)
        n_ok = sum(s["ok"] for s in report.waypoints)
        if n_ok < len(report.waypoints):
            failures.append(f"{len(report.waypoints) - n_ok} of {len(report.waypoints)} waypoints are blocked or "
                            f"not reachable from waypoint 1")
    if corridors is not None:
        results = report.corridors = corridor_check(grid, corridors, resolution=res, origin=origin,
                                                    robot_radius=radius, length_factor=corridor_factor,
                                                    unknown=unknown, free=free)
        n_ok = sum(r["passable"] for r in results)
        n_in = sum(r["entered"] for r in results)
        share = n_ok / len(results) if results else 0.0
        share_in = n_in / len(results) if results else 0.0
        if not results:
            failures.append(f"{sources.get('rows', 'the row file')} holds no corridors")
        elif share < min_passable:
            failures.append(f"{n_ok}/{len(results)} corridors passable ({share:.1%}), under --min-passable "
                            f"{min_passable:.0%}")
        if results and share_in < min_passable:
            failures.append(f"{n_in}/{len(results)} corridors entered ({share_in:.1%}: both ends reachable from "
                            f"the largest free area), under --min-passable {min_passable:.0%}")
    if route is not None:
        _route_requirement(report, grid, free, route, route_corridors, origin, sources)


def _route_requirement(report: CheckReport, grid, free, route: dict, route_corridors, origin, sources) -> None:
    """A route graph (:func:`vinemap.routes.check_route`) or a coverage route
    (:func:`vinemap.cover.check.check_coverage_route`, ``kind: "coverage"`` in the report), on the inflated map."""
    from ..cover.check import check_coverage_route, is_coverage_route

    coverage = is_coverage_route(route)
    check = check_coverage_route if coverage else check_route
    checked = check(grid, route, resolution=report.resolution, origin=origin, robot_radius=report.robot_radius,
                    corridors=route_corridors, unknown=report.unknown, free=free)
    if route_corridors is None:
        checked["off_corridor"] = None
    report.route = dict(checked, path=sources.get("route"), **({"kind": "coverage"} if coverage else {}))
    what = "coverage route" if coverage else "route graph"
    report.failures.extend(f"{what}: {f}" for f in checked["failures"])


def waypoint_check(grid, points, *, resolution: float, origin, robot_radius: float = 0.0,
                   unknown: str = "obstacle", free=None) -> list[dict]:
    """Each waypoint: inside the map, free for the robot, and in the same free component as waypoint 1.

    ``points`` are ``(K, 2)`` map-frame metres; ``free`` the inflated map when the caller has it
    (:func:`~vinemap.planning.search.free_space` of the same grid and options).  Components are those A*
    moves in (:func:`~vinemap.planning.search.free_components`).  Returns one dict per waypoint:
    ``index`` (from 1), ``x``, ``y``, ``row``, ``col``, ``ok`` and, when not ok, the ``reason``.

    Examples
    --------
    >>> g = np.zeros((4, 6), np.int8); g[:, 3] = 100
    >>> [w["ok"] for w in waypoint_check(g, [(0.5, 0.5), (2.5, 0.5), (5.5, 0.5)], resolution=1.0, origin=(0, 0))]
    [True, True, False]
    """
    res = check_positive("resolution", resolution)
    if free is None:
        free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    labels, _ = free_components(free)
    return _waypoint_entries(free, labels, np.asarray(points, float).reshape(-1, 2), resolution=res,
                             origin=origin, robot_radius=robot_radius, unknown=unknown)


def _waypoint_entries(free, labels, stops: np.ndarray, *, resolution, origin, robot_radius, unknown) -> list[dict]:
    h, w = free.shape
    rr, cc = xy_to_cell(stops[:, 0], stops[:, 1], resolution=resolution, origin=origin, shape=free.shape)
    out, first = [], None
    for i, (x, y, r, c) in enumerate(zip(stops[:, 0], stops[:, 1], rr, cc), start=1):
        entry = {"index": i, "x": float(x), "y": float(y), "row": int(r), "col": int(c), "ok": False}
        if not (0 <= r < h and 0 <= c < w):
            entry["reason"] = "outside the map"
        elif not free[r, c]:
            entry["reason"] = f"blocked (an obstacle{'' if unknown == 'free' else ' or unknown cell'} within " \
                              f"the robot radius {robot_radius:g} m)"
        else:
            label = int(labels[r, c])
            if first is None:
                first = label
            entry["ok"] = label == first
            if not entry["ok"]:
                entry["reason"] = "not reachable from waypoint 1 (another connected component of free space)"
        out.append(entry)
    return out
