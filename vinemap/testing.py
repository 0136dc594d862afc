"""Helpers for users' own test suites.

>>> from vinemap.testing import assert_navigable
>>> assert_navigable("maps/vineyard.yaml", pairs=20, robot_radius=0.35)  # doctest: +SKIP
"""

from __future__ import annotations

import os

from .errors import NavigabilityError

__all__ = ["assert_navigable"]


def assert_navigable(map_path: str | os.PathLike, pairs: int = 10, robot_radius: float = 0.0, *,
                     seed: int = 0, unknown: str = "obstacle", **options):
    """Assert that a robot can plan on a map file (as ``vinemap check`` does).

    Reads the map with :func:`vinemap.io.mapfile.read_map` and runs
    :func:`vinemap.plan.check_navigability`: A* and OMPL must find validated
    paths of similar length between *pairs* random points of the largest
    free-space component and must find none between different components.
    Its further checks run too when asked for: ``waypoints=`` (map-frame
    points that must be free and mutually reachable), ``corridors=`` (row
    corridors that must be passable, with ``min_passable`` and
    ``corridor_factor``), ``route=`` (a route graph document) and
    ``min_largest_share=``, all on the map inflated once.

    Parameters
    ----------
    map_path : path-like
        The map YAML file.
    pairs : int
        Random start/goal pairs.
    robot_radius : float
        Robot radius in metres; obstacles are inflated by it.
    seed : int
        Seed of the start/goal draws and of OMPL (same seed, same result).
    unknown : {'obstacle', 'free'}
        How to treat unknown cells.
    **options
        Further keyword arguments of :func:`~vinemap.plan.check_navigability`
        (``length_factor``, ``planners``, ``time_limit``, ``waypoints``,
        ``corridors``, ...).

    Returns
    -------
    report : vinemap.plan.CheckReport
        The passing report.

    Raises
    ------
    NavigabilityError
        The check failed; the message is the report's summary.  It derives
        from :class:`AssertionError`, so pytest shows it as a failed assert.
    MapFormatError
        The map cannot be read.
    """
    from .io.mapfile import read_map
    from .planning.check import check_navigability

    occ = read_map(map_path)
    meta = occ.metadata
    report = check_navigability(occ.grid, resolution=meta.resolution, origin=meta.origin,
                                robot_radius=robot_radius, pairs=pairs, seed=seed, unknown=unknown, **options)
    if not report.ok:
        raise NavigabilityError(f"{map_path} is not navigable:\n{report.summary()}")
    return report
