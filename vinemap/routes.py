"""Route graphs of a row map for nav2's Route Server (``vinemap build --rows``, ``vinemap check --route``).

A vineyard robot drives the inter-rows and turns in the headlands.  The graph
has a node at each end of every corridor that a robot of the given radius can
drive end to end (the corridor check of :func:`vinemap.planning.corridors.corridor_check`),
an edge each way along every such corridor's mid-line, and *links*: edges
each way between corridor ends that the grid A* (:func:`vinemap.planning.search.astar_path`)
joins on the map inflated by the robot radius: each end with its nearest
others (headland turns within a parcel, tracks between parcels), then the
closest reachable ends of the pieces that are still apart, until every piece
that the map lets the robot reach is one.  Every edge's geometry is a path the
robot can drive on the map the graph ships with.

The file (:func:`route_feature_collection`) is what nav2's
``GeoJsonGraphFileLoader`` reads (``../shared/reference/nav2-route-graph.md``):
``Point`` nodes and ``MultiLineString`` edges with unsigned ids unique across
both, ``startid``/``endid``, ``cost`` (metres), ``overridable`` and flat
``metadata``.  nav2 keeps coordinates as float32, 0.5 m steps at UTM
northings, so the graph is written in a frame whose numbers are small: the map
frame itself for a ``--local-frame`` map (``frame: map``), otherwise the frame
``vinemap_route``, the map frame shifted so that the map's lower-left corner is
(0, 0) (the file's ``vinemap.frame_origin`` gives that corner in the map
frame).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .grid import cell_to_xy, xy_to_cell
from .planning.corridors import corridor_check
from .planning.search import astar_searcher, free_components, free_space, segment_is_free

__all__ = ["RouteGraph", "route_graph", "route_feature_collection", "check_route", "shortest_routes",
           "ROUTE_FRAME"]

#: the graph's frame for maps whose frame is the raster's CRS: the map frame shifted to the map's corner
ROUTE_FRAME = "vinemap_route"
#: metres around the corridor ends where the fronts that find neighbouring ends grow
FRONT_REACH_M = 80.0


@dataclass(frozen=True)
class RouteGraph:
    """Nodes and directed edges of a corridor network, in the map frame (metres).

    ``nodes``: dicts ``id``, ``xy`` (2,), ``parcel``, ``corridor``, ``end`` (0 first point, 1 last);
    ``edges``: dicts ``id``, ``start``, ``end`` (node ids), ``kind`` (``corridor``, ``headland`` within a parcel,
    ``track`` between parcels), ``cost`` (length, m), ``xy`` (K, 2) and the ``parcels``/``corridor`` it serves;
    ``skipped``: the corridors left out, each with its ``reason``; ``components``: node count of each connected
    piece, largest first.
    """

    nodes: list
    edges: list
    skipped: list = field(default_factory=list)
    components: tuple = ()
    robot_radius: float = 0.0


def _find(parent, i):
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def _union(parent, a, b) -> bool:
    ra, rb = _find(parent, a), _find(parent, b)
    if ra == rb:
        return False
    parent[max(ra, rb)] = min(ra, rb)
    return True


def _simplified(free, cells: np.ndarray) -> np.ndarray:
    """A* cells thinned to the corners of a polyline that stays on free cells (else every cell)."""
    import cv2

    if len(cells) <= 2:
        return cells
    pts = cv2.approxPolyDP(cells[:, ::-1].astype(np.int32).reshape(-1, 1, 2), 0.5, False)[:, 0, ::-1]
    if all(segment_is_free(free, tuple(map(float, a)), tuple(map(float, b))) for a, b in zip(pts[:-1], pts[1:])):
        return pts
    return cells


def _drivable_line(free, xy: np.ndarray, res: float, origin, shape, tolerance: float):
    """The way a robot drives a corridor: its mid-line where the robot can follow it on the map; else an
    A* path that keeps within ``tolerance`` metres of the mid-line (the mid-line passes within the robot
    radius of a vine somewhere), thinned, its ends the mid-line's; None when there is none."""
    import cv2

    H, W = shape
    rc = np.stack([H - (xy[:, 1] - origin[1]) / res - 0.5, (xy[:, 0] - origin[0]) / res - 0.5], axis=1)
    if all(segment_is_free(free, tuple(a), tuple(b)) for a, b in zip(rc[:-1], rc[1:])):
        return xy
    pad = int(math.ceil(tolerance / res)) + 2
    r0, c0 = np.maximum(np.floor(rc.min(0)).astype(int) - pad, 0)
    r1, c1 = np.minimum(np.ceil(rc.max(0)).astype(int) + pad + 1, (H, W))
    band = np.zeros((r1 - r0, c1 - c0), np.uint8)  # cells whose centres lie within the tolerance
    cv2.polylines(band, [np.round((rc - (r0, c0))[:, ::-1] * 16).astype(np.int32)], False, 1,
                  thickness=max(1, int(2 * tolerance / res)), lineType=cv2.LINE_8, shift=4)
    local = free[r0:r1, c0:c1] & band.astype(bool)
    found = astar_searcher(local)(np.rint(rc[0]).astype(int) - (r0, c0), np.rint(rc[-1]).astype(int) - (r0, c0))
    if found is None:
        return None
    cells = found[0] + (r0, c0)
    x, y = cell_to_xy(cells[:, 0], cells[:, 1], resolution=res, origin=origin, shape=shape)
    line = np.concatenate([xy[:1], np.stack([x, y], axis=1), xy[-1:]])
    if _point_to_polyline(line, xy).max() > tolerance or _point_to_polyline(xy, line).max() > tolerance:
        return None  # the band's cells reach a hair further than the tolerance
    return line


def _front_neighbours(free: np.ndarray, cells: np.ndarray, reach_px: float) -> list[tuple[int, int]]:
    """Pairs of seeds (corridor ends) whose regions of free space meet: a front grows from every seed at
    once over the free cells (scikit-image's ``MCP_Connect``, 8-connected), and two seeds are neighbours
    where their fronts touch.  These are the ends a robot reaches from one another without passing
    closer to a third: the links of a sparse network whose routes follow free space."""
    from skimage.graph import MCP_Connect

    H, W = free.shape
    ok = [k for k, (r, c) in enumerate(cells) if 0 <= r < H and 0 <= c < W and free[r, c]]
    if len(ok) < 2:
        return []
    pairs: set = set()

    class Fronts(MCP_Connect):
        def create_connection(self, id1, id2, pos1, pos2, cost1, cost2):
            if id1 != id2:
                pairs.add((min(id1, id2), max(id1, id2)))

    # the fronts need only the free space near the ends: farther away (open fields) they would grow for nothing;
    # ends further apart than twice this are joined through others, or when the pieces are joined
    import cv2

    seeds = np.ones((H, W), np.uint8)
    seeds[cells[ok, 0], cells[ok, 1]] = 0
    near = cv2.distanceTransform(seeds, cv2.DIST_L2, 5) <= reach_px
    costs = np.where(free & near, 1.0, np.inf)
    Fronts(costs, fully_connected=True).find_costs([tuple(int(v) for v in cells[k]) for k in ok])
    return sorted((ok[a], ok[b]) for a, b in pairs)


def _corridor_edges(free, corridors, checks, res: float, origin, shape, tolerance: float):
    """The nodes (both ends) and edges (each way) of every corridor the robot drives, and the corridors
    left out with the reason: ``(nodes, edges, skipped)``."""
    nodes, edges, skipped = [], [], []
    for c, chk in zip(corridors, checks):
        if not chk["passable"]:
            skipped.append({"parcel": c.get("parcel"), "corridor": c.get("index"), "reason": chk["reason"]})
            continue
        xy = np.asarray(c["xy"], float)
        line = _drivable_line(free, xy, res, origin, shape, tolerance)
        if line is None:
            skipped.append({"parcel": c.get("parcel"), "corridor": c.get("index"),
                            "reason": f"no way for the robot within {tolerance:g} m of its mid-line"})
            continue
        for end, p in enumerate((xy[0], xy[-1])):
            nodes.append({"id": len(nodes) + 1, "xy": p, "parcel": c.get("parcel"), "corridor": c.get("index"),
                          "end": end})
        a, b = nodes[-2]["id"], nodes[-1]["id"]
        length = float(np.hypot(*np.diff(line, axis=0).T).sum())
        for s, e, line in ((a, b, line), (b, a, line[::-1])):
            edges.append({"start": s, "end": e, "kind": "corridor", "cost": length, "xy": line,
                          "parcels": [c.get("parcel")], "corridor": c.get("index")})
    return nodes, edges, skipped


def _join_pieces(free, parent: list, cells: np.ndarray, d: np.ndarray, link) -> None:
    """Join the pieces of the graph still apart, closest ends first (``link(i, j)`` plans one), until no
    piece can reach another: only ends in one free area of the inflated map can be joined, and those
    always can."""
    n = len(cells)
    area, _ = free_components(free)  # as A* moves: 8-connected, no corner cutting
    H, W = free.shape
    inside = (cells[:, 0] >= 0) & (cells[:, 0] < H) & (cells[:, 1] >= 0) & (cells[:, 1] < W)
    node_area = np.where(inside, area[np.clip(cells[:, 0], 0, H - 1), np.clip(cells[:, 1], 0, W - 1)], 0)
    node_area = np.where(node_area > 0, node_area, -1 - np.arange(n))  # a blocked end joins nothing
    while True:
        roots = np.array([_find(parent, i) for i in range(n)])
        if len(set(roots.tolist())) == 1:
            break
        apart = d.copy()
        apart[(roots[:, None] == roots[None, :]) | (node_area[:, None] != node_area[None, :])] = np.inf
        joined = False
        for flat in np.argsort(apart, axis=None, kind="stable")[:200]:  # the closest pairs across pieces
            i, j = divmod(int(flat), n)
            if not np.isfinite(apart[i, j]) or i > j:
                continue
            if link(i, j):  # around whatever parts them
                joined = True
                break
        if not joined:
            break


def route_graph(grid: np.ndarray, corridors: list[dict], *, resolution: float, origin, robot_radius: float = 0.3,
                neighbours: int = 4, corridor_factor: float = 1.15,
                corridor_tolerance: float = 0.3, unknown: str = "obstacle") -> RouteGraph:
    """The route graph of a row map's corridors (see the module docstring).

    Parameters
    ----------
    grid : (H, W) int array
        The occupancy grid (-1 unknown, 0 free, 100 occupied) the robot plans on.
    corridors : list of dict
        ``xy`` ((K, 2) map-frame mid-line points), ``parcel``, ``index`` (as
        :func:`vinemap.io.vector.read_corridors` gives them, shifted to the map frame).
    resolution, origin
        The map's cell size (m) and origin (lower-left corner, map frame).
    robot_radius : float
        Metres; every edge is drivable by a disc of this radius.
    neighbours : int
        Links tried from each corridor end to its nearest other ends.
    corridor_factor : float
        A corridor is driven end to end when A* does so within this factor of the mid-line's length.
    corridor_tolerance : float
        Metres: a corridor edge follows the mid-line, or where the robot cannot, an A* path that keeps this
        close to it (else the corridor is left out, with the reason).
    """
    res = float(resolution)
    grid = np.asarray(grid)
    free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    checks = corridor_check(grid, corridors, resolution=res, origin=origin, robot_radius=robot_radius,
                            length_factor=corridor_factor, unknown=unknown, free=free)
    search = astar_searcher(free)
    nodes, edges, skipped = _corridor_edges(free, corridors, checks, res, origin, grid.shape, corridor_tolerance)
    n = len(nodes)
    parent = list(range(n))
    for i in range(0, n, 2):
        _union(parent, i, i + 1)
    if n:
        pts = np.array([nd["xy"] for nd in nodes])
        rr, cc = xy_to_cell(pts[:, 0], pts[:, 1], resolution=res, origin=origin, shape=grid.shape)
        cells = np.stack([rr, cc], axis=1).astype(int)
        d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
        d[np.arange(n), np.arange(n)] = np.inf
        d[np.arange(0, n, 2), np.arange(1, n, 2)] = d[np.arange(1, n, 2), np.arange(0, n, 2)] = np.inf
    tried: set = set()

    def link(i, j) -> bool:
        """Plan a link between nodes i and j; add it each way when A* finds one (however it winds: a long
        way round is still the way the map allows)."""
        key = (min(i, j), max(i, j))
        if key in tried:
            return False
        tried.add(key)
        found = search(cells[i], cells[j])
        if found is None:
            return False
        path, plen = found
        simple = _simplified(free, path)
        x, y = cell_to_xy(simple[:, 0], simple[:, 1], resolution=res, origin=origin, shape=grid.shape)
        # from each end to its cell's centre (inside that free cell), then the path's corners
        line = np.concatenate([pts[i][None], np.stack([x, y], axis=1), pts[j][None]])
        length = float(np.hypot(*np.diff(line, axis=0).T).sum())
        same = nodes[i]["parcel"] == nodes[j]["parcel"]
        ps = [nodes[i]["parcel"]] if same else [nodes[i]["parcel"], nodes[j]["parcel"]]
        for s, e, ln in ((i, j, line), (j, i, line[::-1])):
            edges.append({"start": nodes[s]["id"], "end": nodes[e]["id"], "kind": "headland" if same else "track",
                          "cost": length, "xy": ln, "parcels": ps, "corridor": None})
        _union(parent, i, j)
        return True

    for i, j in _front_neighbours(free, cells, FRONT_REACH_M / res):  # ends whose free-space regions touch
        link(i, j)
    for i in range(n):  # and each end's nearest others in a straight line
        for j in np.argsort(d[i], kind="stable")[:neighbours]:
            if np.isfinite(d[i, j]):
                link(i, int(j))
    if n:  # join the pieces still apart, closest ends first
        _join_pieces(free, parent, cells, d, link)
    comps = {}
    for i in range(n):
        comps[_find(parent, i)] = comps.get(_find(parent, i), 0) + 1
    for k, e in enumerate(edges):
        e["id"] = n + k + 1
    return RouteGraph(nodes, edges, skipped, tuple(sorted(comps.values(), reverse=True)), float(robot_radius))


def shortest_routes(edges, start) -> dict:
    """Length of the shortest route from node ``start`` to every node it reaches (Dijkstra), over directed
    ``edges`` given as ``(start, end, cost)`` triples: ``{node: metres}``.

    Examples
    --------
    >>> shortest_routes([(1, 2, 3.0), (2, 3, 1.5), (1, 3, 5.0), (3, 1, 9.0)], 1)
    {1: 0.0, 2: 3.0, 3: 4.5}
    """
    import heapq

    adj: dict = {}
    for s, e, c in edges:
        adj.setdefault(s, []).append((e, float(c)))
    dist, heap = {start: 0.0}, [(0.0, start)]
    while heap:
        d0, u = heapq.heappop(heap)
        if d0 > dist[u]:
            continue
        for v, c in adj.get(u, []):
            if d0 + c < dist.get(v, math.inf):
                dist[v] = d0 + c
                heapq.heappush(heap, (d0 + c, v))
    return dict(sorted(dist.items()))


def _coords(xy, offset, digits=3):
    return [round(float(xy[0]) - offset[0], digits), round(float(xy[1]) - offset[1], digits)]


def route_feature_collection(graph: RouteGraph, *, frame: str, offset=(0.0, 0.0), name: str = "route") -> dict:
    """The graph as nav2's GeoJSON route graph: map-frame coordinates minus ``offset``, nodes in ``frame``.

    ``offset`` is the map-frame point that is (0, 0) in ``frame`` (see the module docstring); it is written
    as ``vinemap.frame_origin`` beside the features (nav2's loader reads only ``features``).
    """
    feats = []
    for nd in graph.nodes:
        meta = {"kind": "corridor_end", "end": int(nd["end"])}
        if nd["parcel"] is not None:
            meta["parcel"] = int(nd["parcel"])
        if nd["corridor"] is not None:
            meta["corridor"] = int(nd["corridor"])
        feats.append({"type": "Feature", "properties": {"id": int(nd["id"]), "frame": frame, "metadata": meta},
                      "geometry": {"type": "Point", "coordinates": _coords(nd["xy"], offset)}})
    for e in graph.edges:
        meta = {"kind": e["kind"], "parcels": [int(p) for p in e["parcels"] if p is not None]}
        if e["corridor"] is not None:
            meta["corridor"] = int(e["corridor"])
        feats.append({"type": "Feature",
                      "properties": {"id": int(e["id"]), "startid": int(e["start"]), "endid": int(e["end"]),
                                     "cost": round(float(e["cost"]), 3), "overridable": True, "metadata": meta},
                      "geometry": {"type": "MultiLineString", "coordinates": [[_coords(p, offset) for p in e["xy"]]]}})
    return {"type": "FeatureCollection", "name": name,
            "vinemap": {"frame": frame, "frame_origin": [float(offset[0]), float(offset[1])],
                        "robot_radius_m": graph.robot_radius, "nodes": len(graph.nodes), "edges": len(graph.edges),
                        "components": list(graph.components),
                        "skipped_corridors": [{k: v for k, v in s.items() if v is not None} for s in graph.skipped]},
            "features": feats}


def _uint(v) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and 0 <= v < 2 ** 32


def _point_to_polyline(p: np.ndarray, line: np.ndarray) -> np.ndarray:
    """Distance of each point of ``p`` (N, 2) to the polyline ``line`` (K, 2)."""
    if len(line) == 1:
        return np.hypot(*(p - line[0]).T)
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(((p[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18)[None], 0, 1)
    q = a[None] + t[..., None] * ab[None]
    return np.hypot(*(p[:, None, :] - q).transpose(2, 0, 1)).min(axis=1)


def _read_graph(feats: list, meta: dict, failures: list) -> tuple[dict, list]:
    """The nodes ``{id: xy}`` and edges ``[(id, start, end, xy, metadata)]`` of a route graph's features,
    shifted into the map frame; every problem nav2's loader would have is added to ``failures``."""
    off = meta.get("frame_origin", [0.0, 0.0])
    try:
        off = np.asarray(off, float).reshape(2)
    except (TypeError, ValueError):
        off = np.zeros(2)
        failures.append("vinemap.frame_origin is not a pair of numbers")
    nodes, edges, ids = {}, [], set()
    for k, f in enumerate(feats):
        g = f.get("geometry") if isinstance(f, dict) else None
        props = f.get("properties") if isinstance(f, dict) else None
        gtype = g.get("type") if isinstance(g, dict) else None
        if gtype is None or not isinstance(props, dict):
            failures.append(f"feature {k}: no geometry type or no properties (nav2's loader may crash on it)")
            continue
        fid = props.get("id")
        if not _uint(fid):
            failures.append(f"feature {k}: id {fid!r} is not an unsigned 32-bit integer")
            continue
        if fid in ids:
            failures.append(f"feature {k}: id {fid} is used twice")
        ids.add(fid)
        try:
            if gtype == "Point":
                if not isinstance(props.get("frame", "map"), str):
                    failures.append(f"node {fid}: frame is not a string")
                nodes[fid] = np.asarray(g["coordinates"][:2], float) + off
            elif gtype in ("LineString", "MultiLineString"):
                s, e = props.get("startid"), props.get("endid")
                if not (_uint(s) and _uint(e)):
                    failures.append(f"edge {fid}: startid/endid {s!r}/{e!r} are not unsigned integers")
                    continue
                cost = props.get("cost", 0.0)
                if not isinstance(cost, (int, float)) or isinstance(cost, bool) or not math.isfinite(cost):
                    failures.append(f"edge {fid}: cost {cost!r} is not a number")
                if not isinstance(props.get("overridable", True), bool):
                    failures.append(f"edge {fid}: overridable is not a JSON boolean")
                lines = [g["coordinates"]] if gtype == "LineString" else g["coordinates"]
                xy = np.concatenate([np.asarray(ln, float)[:, :2] for ln in lines]) + off
                if xy.ndim != 2 or not np.isfinite(xy).all():
                    raise ValueError
                edges.append((fid, s, e, xy, props.get("metadata") if isinstance(props.get("metadata"), dict)
                              else {}))
        except (TypeError, ValueError, KeyError, IndexError):
            failures.append(f"feature {k} (id {fid}): bad coordinates")
    return nodes, edges


def _pieces(free, nodes: dict, edges: list, res: float, origin, robot_radius: float, failures: list) -> dict:
    """The graph's connected pieces ``{root: [node ids]}``; a node off the free cells, or two pieces in one
    free area of the map, is added to ``failures``."""
    H, W = free.shape
    ids_n = sorted(nodes)
    index = {n: i for i, n in enumerate(ids_n)}
    parent = list(range(len(ids_n)))
    for _, s, e, _, _ in edges:
        if s in index and e in index:
            _union(parent, index[s], index[e])
    pieces: dict = {}
    for i in range(len(ids_n)):
        pieces.setdefault(_find(parent, i), []).append(ids_n[i])
    if nodes:
        labels, _ = free_components(free)  # as A* moves: 8-connected, no corner cutting
        pts = np.array([nodes[n] for n in ids_n])
        rr, cc = xy_to_cell(pts[:, 0], pts[:, 1], resolution=res, origin=origin, shape=free.shape)
        inside = (rr >= 0) & (rr < H) & (cc >= 0) & (cc < W)
        lab = np.where(inside, labels[np.clip(rr, 0, H - 1), np.clip(cc, 0, W - 1)], 0)
        for n, ok in zip(ids_n, inside & (lab > 0)):
            if not ok:
                failures.append(f"node {n} is not on a free cell for a {robot_radius:g} m robot")
                break
        area_pieces: dict = {}
        for root, members in pieces.items():
            for a in {int(lab[index[m]]) for m in members} - {0}:
                area_pieces.setdefault(a, set()).add(root)
        split = [a for a, ps in area_pieces.items() if len(ps) > 1]
        if split:
            failures.append(f"the graph is in {len(pieces)} pieces, {max(len(area_pieces[a]) for a in split)} of "
                            f"them in one free area of the map: the map connects what the graph does not")
    return pieces


def check_route(grid: np.ndarray, doc: dict, *, resolution: float, origin, robot_radius: float = 0.35,
                corridors: list[dict] | None = None, tolerance: float = 0.3, unknown: str = "obstacle",
                free=None) -> dict:
    """Check a route graph (a GeoJSON document as :func:`route_feature_collection` writes it) against a map.

    * the document is one nav2's loader takes (``../shared/reference/nav2-route-graph.md``): every feature
      has a geometry type; nodes have unsigned 32-bit ids and string frames; edges unsigned ids, a
      ``startid`` and ``endid`` that name nodes, and a numeric ``cost``; ids are unique across both;
    * every edge's geometry (and every node) is free for a disc robot of ``robot_radius`` on ``grid``;
    * the graph is one piece wherever the map connects its nodes: no two pieces have nodes in the same
      connected free area of the inflated map;
    * with ``corridors`` (map frame, as :func:`route_graph` takes them), every ``corridor`` edge lies within
      ``tolerance`` metres of its corridor's mid-line, and that mid-line within ``tolerance`` of the edge.

    Coordinates are read in the document's frame and shifted by its ``vinemap.frame_origin`` (0, 0 if
    absent) into the map frame.  ``free`` is the inflated map when the caller has it already
    (:func:`~vinemap.planning.search.free_space` of the same grid, radius and ``unknown``, as
    :func:`vinemap.planning.check.check_navigability` passes it).  Returns a dict: ``nodes``, ``edges``,
    ``pieces`` (node counts, largest first), ``blocked_edges`` and ``off_corridor`` (edge ids), ``failures``
    (one line each; empty when it holds).
    """
    failures: list[str] = []
    feats = doc.get("features") if isinstance(doc, dict) else None
    if not isinstance(feats, list):
        return {"nodes": 0, "edges": 0, "pieces": [], "blocked_edges": [], "off_corridor": [],
                "failures": ["not a GeoJSON FeatureCollection (no features array)"]}
    meta = doc.get("vinemap") if isinstance(doc.get("vinemap"), dict) else {}
    nodes, edges = _read_graph(feats, meta, failures)
    for fid, s, e, _, _ in edges:
        if s not in nodes or e not in nodes:
            failures.append(f"edge {fid}: startid {s} or endid {e} names no node (nav2's loader refuses the graph)")
    if not nodes or not edges:
        failures.append("the graph needs at least one node and one edge")
    res = float(resolution)
    if free is None:
        free = free_space(grid, robot_radius=robot_radius, resolution=res, unknown=unknown)
    H, W = free.shape
    ox, oy = float(origin[0]), float(origin[1])

    def cont(xy):  # map frame -> continuous (row, col) cell coordinates
        return np.stack([H - (xy[:, 1] - oy) / res - 0.5, (xy[:, 0] - ox) / res - 0.5], axis=1)

    blocked = []
    for fid, s, e, xy, _ in edges:
        rc = cont(xy)
        if len(rc) == 1:
            rc = np.concatenate([rc, rc])
        if not all(segment_is_free(free, tuple(a), tuple(b)) for a, b in zip(rc[:-1], rc[1:])):
            blocked.append(fid)
    if blocked:
        failures.append(f"{len(blocked)} edge(s) not free for a {robot_radius:g} m robot, e.g. edge {blocked[0]}")
    pieces = _pieces(free, nodes, edges, res, origin, robot_radius, failures)
    off_corridor = []
    if corridors is not None:
        by_key: dict = {}  # a parcel's corridor index may name several pieces (split where the rows break)
        for c in corridors:
            by_key.setdefault((c.get("parcel"), c.get("index")), []).append(np.asarray(c["xy"], float))
        for fid, s, e, xy, m in edges:
            if m.get("kind") != "corridor":
                continue
            parcels = m.get("parcels") or [None]
            mids = by_key.get((parcels[0], m.get("corridor")), [])
            if not any(_point_to_polyline(xy, mid).max() <= tolerance and
                       _point_to_polyline(mid, xy).max() <= tolerance for mid in mids):
                off_corridor.append(fid)
        if off_corridor:
            failures.append(f"{len(off_corridor)} corridor edge(s) further than {tolerance:g} m from their "
                            f"corridor's mid-line (or naming no corridor of the row file), e.g. edge {off_corridor[0]}")
    return {"nodes": len(nodes), "edges": len(edges), "pieces": sorted((len(v) for v in pieces.values()),
                                                                         reverse=True),
            "blocked_edges": blocked, "off_corridor": off_corridor, "failures": failures}
