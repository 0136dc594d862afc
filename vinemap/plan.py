"""Path planning on occupancy grids: grid A*, OMPL sampling planners and checks (the public names).

The planning API in one place, as it always was: the code lives in :mod:`vinemap.planning`, one module per
job (``search``: free space and A*; ``ompl``; ``plan``: one query; ``corridors``; ``check``: every check of a
map), and the coordinates in :mod:`vinemap.grid`.  It is pure: it takes an ``(H, W)`` int8 occupancy grid
(``-1`` unknown, ``0`` free, ``100`` occupied, image order) plus its resolution and origin, and returns arrays
and dataclasses; it never reads files or prints.  :mod:`vinemap.planning.search` documents the coordinates
and the connectivity the planners share.
"""

from __future__ import annotations

from .grid import cell_to_xy, xy_to_cell
from .planning.check import CheckReport, PairCheck, check_navigability, waypoint_check
from .planning.corridors import corridor_check, passable
from .planning.ompl import MAX_TIME_S, OMPL_PLANNERS, OmplStats, ompl_path
from .planning.plan import PLANNERS, PlanResult, plan
from .planning.search import (astar_path, astar_searcher, free_components, free_space, segment_is_free,
                              validate_path)

__all__ = [
    "astar_searcher",
    "PLANNERS",
    "OMPL_PLANNERS",
    "free_space",
    "free_components",
    "astar_path",
    "ompl_path",
    "OmplStats",
    "segment_is_free",
    "validate_path",
    "xy_to_cell",
    "cell_to_xy",
    "PlanResult",
    "plan",
    "PairCheck",
    "CheckReport",
    "check_navigability",
    "waypoint_check",
    "corridor_check",
    "passable",
    "MAX_TIME_S",
]
