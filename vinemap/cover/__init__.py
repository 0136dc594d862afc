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
  checked on the map inflated by the robot radius; where the bare curve hits the
  rows' ends, straight run-outs out of the rows come first.  Where the turning
  radius exceeds half the row spacing a forward U-turn into the next corridor
  needs a wide loop, which the headland often has no room for: the order then
  skips corridors (Fields2Cover's skip / alternating pattern), because the costs
  say so.
* **Transfer legs**, where no curve is free: a shortest grid path on the inflated
  map (one bounded Dijkstra distance field per corridor end serves every
  transfer out of it; A* beyond it) with a curve onto and off it (``sharp``
  where no curve fits: the heading jumps there; such transfers are priced
  ``SHARP_PENALTY_TURNS`` U-turns extra in the order's costs, so they are the
  last resort).  Parcels are joined by transfers.

The order: corridors are grouped per parcel (and free area of the map); within
a group the order and the direction of each corridor solve a small asymmetric
travelling-salesman problem over corridor ends (exact dynamic programming for up to
``EXACT_MAX`` corridors, else greedy + 2-opt with segment reversal + or-opt), with costs
evaluated lazily: curve lengths first, replaced by the true cost (the
transfer, where the curve is blocked) of every transition the tour uses until
the tour uses only true costs.  The groups' tours are then ordered (and each
driven forwards or backwards) by the same tour search over their end points.

Modules: :mod:`.model` (the results), :mod:`.space` (the inflated map),
:mod:`.turns` (curves and transfers), :mod:`.order` (tours), :mod:`.plan`
(:func:`coverage_plan`), :mod:`.files` (GeoJSON, CSV, nav2 waypoints),
:mod:`.check` (:func:`check_coverage_route`).

References
----------
Dubins (1957), On curves of minimal length with a constraint on average curvature.
:DOI:`10.2307/2372560`.  Reeds & Shepp (1990), Optimal paths for a car that goes both forwards and
backwards. :DOI:`10.2140/pjm.1990.145.367`.  Mier, Valente & de Bruin (2023), Fields2Cover: an open-source
coverage path planning library for unmanned agricultural vehicles. :DOI:`10.1109/LRA.2023.3248439`.
"""

from __future__ import annotations

from .check import check_coverage_route, is_coverage_route
from .files import coverage_csv, coverage_feature_collection, nav2_waypoints
from .model import LEG_KINDS, TURN_MODELS, CoverageLeg, CoveragePlan
from .plan import coverage_plan

__all__ = ["CoverageLeg", "CoveragePlan", "coverage_plan", "coverage_feature_collection", "coverage_csv",
           "nav2_waypoints", "check_coverage_route", "is_coverage_route", "TURN_MODELS", "LEG_KINDS"]
