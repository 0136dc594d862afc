"""OMPL's sampling planners on a free mask, in continuous cell coordinates (:func:`ompl_path`).

OMPL itself is imported only when a query is planned, so the command line starts without it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from ..errors import NoPathError, UsageError
from ..grid import cell_text, check_positive, size_text
from .search import check_free, check_point, segment_free, validate_path

__all__ = ["OMPL_PLANNERS", "MAX_TIME_S", "OmplStats", "ompl_path"]

#: OMPL planners that :func:`ompl_path` accepts (a closed set).
OMPL_PLANNERS = ("rrtconnect", "rrtstar", "bitstar", "prmstar")

#: the longest OMPL time budget: OMPL's deadline (now + budget) overflows for budgets near 1e10 s
#: and then times out at once, so longer budgets are refused rather than silently broken
MAX_TIME_S = 86400.0


def check_time(name: str, value) -> float:
    """A planning time budget in seconds: a finite number in (0, MAX_TIME_S], else a UsageError."""
    t = check_positive(name, value)
    if t > MAX_TIME_S:
        raise UsageError(f"{name} == {t:g} s, must be <= {MAX_TIME_S:g} s (one day).")
    return t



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


def _check_ends(free: np.ndarray, start, goal) -> None:
    """NoPathError unless both continuous cell positions lie inside the grid on free cells."""
    h, w = free.shape
    for name, p in (("start", start), ("goal", goal)):
        if not (-0.5 <= p[0] <= h - 0.5 and -0.5 <= p[1] <= w - 0.5):
            raise NoPathError(f"{name} {cell_text(p)} is outside the grid of {size_text(h, w)}.")
        cell = (min(int(math.floor(p[0] + 0.5)), h - 1), min(int(math.floor(p[1] + 0.5)), w - 1))
        if not free[cell]:
            raise NoPathError(f"{name} {cell_text(p)} (cell {cell_text(cell)}) is inside an obstacle.")


def _simple_setup(free: np.ndarray, cost_threshold: float | None):
    """OMPL's ``SimpleSetup`` over the grid extent: a state is valid on a free cell, a motion when
    :func:`~vinemap.planning.search.segment_free` holds, the objective is path length.  Returns
    ``(ss, si, space, motion)``; the caller keeps *motion* alive while it plans."""
    from ompl import base as ob
    from ompl import geometric as og

    h, w = free.shape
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
            return segment_free(free, s1[0], s1[1], s2[0], s2[1])

    ss.setStateValidityChecker(is_valid)
    si = ss.getSpaceInformation()
    motion = _ExactMotion(si)
    si.setMotionValidator(motion)
    objective = ob.PathLengthOptimizationObjective(si)
    if cost_threshold is not None:
        objective.setCostThreshold(ob.Cost(cost_threshold))
    ss.setOptimizationObjective(objective)
    return ss, si, space, motion


def _solve(free: np.ndarray, start, goal, planner: str, time_limit: float, seed, simplify: bool,
           cost_threshold, res: float):
    """One OMPL run, OMPL's logging silenced: ``(path, seconds, n_states, status)``; NoPathError without an
    exact solution."""
    h, w = free.shape
    from ompl import base as ob
    from ompl import util as ou

    previous_level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        if seed is not None:
            ou.RNG.setSeed(_ompl_seed(seed))
        ss, si, space, motion = _simple_setup(free, cost_threshold)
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
            raise NoPathError(f"{planner} found no exact path from {cell_text(start)} to {cell_text(goal)} "
                              f"(grid {size_text(h, w)} at {res:g} m/cell) within {time_limit:g} s "
                              f"(OMPL status: {status_text}).")
        sol = ss.getSolutionPath()
        path = np.array([(st[0], st[1]) for st in sol.getStates()], float)
    finally:
        ou.setLogLevel(previous_level)
    return path, elapsed, n_states, status_text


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
    free = check_free(free)
    if planner not in OMPL_PLANNERS:
        raise UsageError(f"planner == {planner!r}, must be one of {', '.join(map(repr, OMPL_PLANNERS))}.")
    time_limit = check_time("time_limit", time_limit)
    res = check_positive("resolution", resolution)
    if cost_threshold is not None:
        cost_threshold = check_positive("cost_threshold", cost_threshold)
    start = check_point("start", start, integer=False)
    goal = check_point("goal", goal, integer=False)
    _check_ends(free, start, goal)
    if start == goal:
        return np.array([start], float), OmplStats(planner, 0.0, 0.0, 0, "Exact solution")

    path, elapsed, n_states, status_text = _solve(free, start, goal, planner, time_limit, seed, simplify,
                                                  cost_threshold, res)
    # The goal region has a 1e-9 tolerance: pin the end points exactly.
    path[0], path[-1] = start, goal
    validate_path(free, path)
    length = float(np.hypot(*np.diff(path, axis=0).T).sum())
    return path, OmplStats(planner, length, elapsed, n_states, status_text)
