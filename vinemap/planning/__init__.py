"""Planning on occupancy grids, one room per job.

=====================  ===================================================================================
``search``             free space (inflation), connected components, the grid graph and A*, exact segment
                       tests, path validation
``ompl``               OMPL's sampling planners (OMPL is imported only when one plans)
``plan``               one query between two map points: :func:`~vinemap.planning.plan.plan`
``corridors``          corridor passability of a row map
``check``              every check of a map on one inflated copy, and its report
=====================  ===================================================================================

The grid itself (cell values, the grid check, cell <-> world coordinates) is :mod:`vinemap.grid`.  The public
names are all importable from :mod:`vinemap.plan`, their home before this package; this ``__init__`` imports
nothing, so a module that needs only the search does not load the checks.
"""
