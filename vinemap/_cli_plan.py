"""Planning subcommands of the ``vinemap`` command line (``vinemap plan``, ``vinemap check``)."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ._cli_common import BoundedInt, echo_path, finite_float
from ._cli_map import (read_north_up as _read, draw_disc as _draw_disc, draw_polyline as _draw_polyline,
                       no_go_picture as _no_go_picture, map_to_px as _map_to_px, datum as _datum,
                       source_to_px as _source_to_px, named_map_files as _map_files,
                       refuse_map_folder_files as _refuse_map_folder_files,
                       refuse_inputs_as_outputs as _refuse_inputs_as_outputs,
                       read_corridors_map_frame as _read_corridors)
from .errors import MapFormatError, NavigabilityError, NoPathError, OutputExistsError, VinemapError
from .grid import cell_to_xy, metres_text as _m
from .planning.check import check_navigability
from .planning.ompl import OMPL_PLANNERS
from .planning.plan import PLANNERS, plan as plan_path
from .planning.search import free_space

__all__ = ["plan", "check", "COMMANDS"]

#: RGB colours of the paths in overlays.
PATH_COLOURS = {"astar": (0, 90, 255), "rrtconnect": (255, 110, 0), "rrtstar": (200, 0, 200),
                "bitstar": (0, 170, 80), "prmstar": (150, 90, 0)}
START_COLOUR, GOAL_COLOUR = (0, 190, 0), (230, 0, 0)


# --------------------------------------------------------------------------- shared options
def _common_options(fn):
    fn = click.option("--time", "time_limit", type=float, default=1.0, show_default=True,
                      callback=finite_float("--time", min_value=0, min_inclusive=False, max_value=86400),
                      help="OMPL planning time budget per run (s, at most 86400).")(fn)
    fn = click.option("--seed", type=BoundedInt(), default=0, show_default=True,
                      help="Random seed (OMPL, and the check's start/goal draws).")(fn)
    fn = click.option("--unknown", type=click.Choice(["obstacle", "free"]), default="obstacle",
                      show_default=True, help="Treat unknown cells as obstacles or as free space.")(fn)
    fn = click.option("--allow-outside", is_flag=True,
                      help="Read a map image that lies outside the YAML file's folder.")(fn)
    fn = click.option("--robot-radius", type=float, default=0.0, show_default=True,
                      callback=finite_float("--robot-radius", min_value=0),
                      help="Robot radius (m): obstacles are inflated by it.")(fn)
    return fn


# --------------------------------------------------------------------------- drawing (pure arrays)


def _overlay_picture(base: np.ndarray, paths: dict, to_px, *, min_size: int = 512, legend=()) -> np.ndarray:
    """Paths (map-frame metres) drawn on an RGB picture; small pictures are enlarged first.

    *to_px* maps (K, 2) map-frame points to (K, 2) float (row, col) pixel
    positions of *base*.  A legend band (the ``legend`` entries, then each
    path, start and goal) is added below the picture, so the picture's pixels
    keep their positions.
    """
    from .render import legend_strip

    h, w = base.shape[:2]
    scale = int(min(8, max(1, min_size // max(h, w))))
    rgb = np.repeat(np.repeat(base, scale, axis=0), scale, axis=1) if scale > 1 else base.copy()
    width = max(1, round(max(h, w) * scale / 200))
    for name, xy in paths.items():
        _draw_polyline(rgb, to_px(xy) * scale, PATH_COLOURS.get(name, (255, 0, 255)), width)
    first = next(iter(paths.values()))
    for xy, colour in ((first[:1], START_COLOUR), (first[-1:], GOAL_COLOUR)):
        p = np.floor(to_px(xy) * scale).astype(np.int64)
        _draw_disc(rgb, p[:, 0], p[:, 1], colour, 2 * width + 1)
    items = list(legend) + [(f"{name} path", PATH_COLOURS.get(name, (255, 0, 255))) for name in paths]
    items += [("start", START_COLOUR), ("goal", GOAL_COLOUR)]
    return np.concatenate([rgb, legend_strip(rgb.shape[1], items)], axis=0)


def _cells_to_px(to_px, meta, shape):
    """(rows, cols) of cell centres -> (K, 2) source-image pixel positions (pixel centres at .5)."""
    def cell_px(rows, cols):
        x, y = cell_to_xy(rows, cols, resolution=meta.resolution, origin=meta.origin, shape=shape)
        return to_px(np.column_stack([x, y]))

    return cell_px


def _tint_no_go(image: np.ndarray, free: np.ndarray, cell_px) -> np.ndarray:
    """Tint, on the source image, the pixels whose map cell the robot's centre may not enter."""
    from .render import INFLATED_COLOUR, overlay

    h, w = free.shape
    # cell centres -> image pixels is affine per axis (north-up maps): invert it per image row and column
    p0, p1 = cell_px(np.array([0.0, h - 1.0]), np.array([0.0, w - 1.0]))
    H, W = image.shape[:2]
    rows = np.arange(H) + 0.5
    cols = np.arange(W) + 0.5
    if h > 1 and p1[0] != p0[0]:
        ci = np.floor((rows - p0[0]) / (p1[0] - p0[0]) * (h - 1) + 0.5).astype(np.int64)
    else:
        ci = np.zeros(H, np.int64)
    if w > 1 and p1[1] != p0[1]:
        cj = np.floor((cols - p0[1]) / (p1[1] - p0[1]) * (w - 1) + 0.5).astype(np.int64)
    else:
        cj = np.zeros(W, np.int64)
    inside_r, inside_c = (ci >= 0) & (ci < h), (cj >= 0) & (cj < w)
    blocked = np.zeros((H, W), bool)
    blocked[np.ix_(inside_r, inside_c)] = ~free[np.ix_(ci[inside_r], cj[inside_c])]
    tinted = overlay(image, np.broadcast_to(np.array(INFLATED_COLOUR, np.uint8), image.shape), alpha=0.5)
    out = image.copy()
    out[blocked] = tinted[blocked]
    return out


def _source_image_path(occ) -> Path:
    src = occ.metadata.extras.get("source_image")
    if not isinstance(src, str) or not src:
        raise VinemapError(f"{occ.yaml_path}: the map YAML names no source_image, so --overlay-image "
                           "has nothing to draw on")
    path = Path(src)
    if not path.is_absolute():
        path = Path(occ.yaml_path).parent / path
    if not path.is_file():
        raise VinemapError(f"{occ.yaml_path}: source_image {src!r} not found ({path}); "
                           "drop --overlay-image or restore the image")
    return path


def _refuse_lonlat(occ, points: dict) -> None:
    """A point outside a projected map that reads as longitude/latitude gets a message that says so."""
    xmin, ymin, xmax, ymax = occ.bounds
    dx, dy = _datum(occ.metadata)
    for name, (x, y) in points.items():
        inside = xmin <= x <= xmax and ymin <= y <= ymax
        if not inside and (dx, dy) != (0.0, 0.0) and xmin <= x - dx <= xmax and ymin <= y - dy <= ymax:
            crs = occ.metadata.extras.get("crs") or "the raster's CRS"
            raise NoPathError(f"{name} ({_m(x)}, {_m(y)}) looks like {crs} coordinates, but this map has a local "
                              f"frame (build --local-frame): map x, y = CRS x, y - datum ({_m(dx)}, {_m(dy)}); "
                              f"give ({_m(x - dx)}, {_m(y - dy)})")
        looks_geographic = abs(x) <= 180 and abs(y) <= 90
        map_far = max(abs(xmin), abs(xmax)) > 360 or max(abs(ymin), abs(ymax)) > 360
        if not inside and looks_geographic and map_far:
            crs = occ.metadata.extras.get("crs")
            frame = f"in {crs}" if isinstance(crs, str) and crs else "in metres"
            raise NoPathError(f"{name} ({_m(x)}, {_m(y)}) looks like longitude/latitude in degrees, but the map is "
                              f"{frame} (x {_m(xmin)}..{_m(xmax)} m, y {_m(ymin)}..{_m(ymax)} m); give map-frame "
                              f"coordinates (for example: echo '{_m(x)} {_m(y)}' | gdaltransform -s_srs EPSG:4326 "
                              f"-t_srs {crs if isinstance(crs, str) and crs else 'THE_MAP_CRS'}), or pixels with --pixels")


def _path_geojson(result, meta) -> bytes:
    """The path as a GeoJSON LineString in the map's CRS (named the way GDAL does), for QGIS next to the map."""
    import json

    from .io.vector import crs_urn

    fc = {"type": "FeatureCollection", "name": result.planner}
    urn = crs_urn(meta.extras.get("crs") if isinstance(meta.extras.get("crs"), str) else None)
    if urn:
        fc["crs"] = {"type": "name", "properties": {"name": urn}}
    fc["features"] = [{"type": "Feature",
                       "properties": {"planner": result.planner, "length_m": round(result.length_m, 3)},
                       "geometry": {"type": "LineString",  # CRS coordinates: map frame + datum
                                    "coordinates": np.round(result.path_xy + _datum(meta), 6).tolist()}}]
    return (json.dumps(fc, allow_nan=False) + "\n").encode()


def _csv_bytes(path_xy: np.ndarray) -> bytes:
    lines = ["x,y"] + [f"{x:.6f},{y:.6f}" for x, y in path_xy]
    return ("\n".join(lines) + "\n").encode("ascii")


def _plan_outputs(names, output, overlay, overlay_image, overwrite: bool):
    """The files `vinemap plan` writes, ``(all outputs, {planner: path file})``; refuses repeated names, and
    existing files without --overwrite."""
    outputs: list[Path] = []
    csv_paths = {}
    if output is not None:
        if len(names) == 1:
            csv_paths[names[0]] = output
        else:
            stem, suffix = output.stem, output.suffix or ".csv"
            csv_paths = {n: output.with_name(f"{stem}_{n}{suffix}") for n in names}
        outputs += csv_paths.values()
    outputs += [p for p in (overlay, overlay_image) if p is not None]
    if len(set(outputs)) != len(outputs):
        raise click.BadParameter("output files must be distinct (-o, --overlay, --overlay-image).")
    if not overwrite:
        for p in outputs:
            if p.exists():
                raise OutputExistsError(f"{p}: output exists; pass --overwrite to replace it")
    return outputs, csv_paths


def _overlay_files(occ, free, paths: dict, overlay, overlay_image, source, robot_radius: float,
                   unknown: str) -> list:
    """``(path, PNG bytes)`` of --overlay (the paths on the map) and --overlay-image (on its source image)."""
    if overlay is None and overlay_image is None:
        return []
    from .io.image import encode_png
    from .render import INFLATED_COLOUR

    meta = occ.metadata
    files = []
    if overlay is not None:
        base, legend = _no_go_picture(occ.grid, free, unknown)
        pic = _overlay_picture(base, paths, _map_to_px(occ.grid.shape, meta.resolution, meta.origin),
                               legend=legend)
        files.append((overlay, encode_png(pic)))
    if overlay_image is not None:
        from .io.image import read_tile

        image = read_tile(source).image
        to_px = _source_to_px(meta, occ.grid.shape, image.shape)
        pic = _overlay_picture(_tint_no_go(image, free, _cells_to_px(to_px, meta, occ.grid.shape)), paths,
                               to_px, min_size=0,
                               legend=[(f"no-go for a {robot_radius:g} m robot (obstacles, inflated)",
                                        INFLATED_COLOUR)])
        files.append((overlay_image, encode_png(pic)))
    return files


# --------------------------------------------------------------------------- plan
@click.command("plan")
@click.argument("map_yaml", metavar="MAP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--start", nargs=2, type=float, required=True, metavar="X Y", callback=finite_float("--start"),
              help="Start position: map-frame metres (or pixel column, row with --pixels).")
@click.option("--goal", nargs=2, type=float, required=True, metavar="X Y", callback=finite_float("--goal"),
              help="Goal position: map-frame metres (or pixel column, row with --pixels).")
@click.option("--pixels", is_flag=True,
              help="--start/--goal are pixel coordinates of the map image: column, row from the top-left.")
@click.option("--planner", type=click.Choice(PLANNERS + ("both",)), default="astar", show_default=True,
              help="Grid A*, an OMPL planner, or 'both' (astar and rrtconnect).")
@_common_options
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the path as CSV (header x,y; map-frame metres), or as a GeoJSON LineString in the "
                   "map's CRS when the name ends in .geojson.  With --planner both, one file per planner: "
                   "NAME_astar.csv, NAME_rrtconnect.csv.")
@click.option("--overlay", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write a PNG of the path(s) drawn on the map.")
@click.option("--overlay-image", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write a PNG of the path(s) drawn on the map's source image (its YAML key source_image).")
@click.option("--overwrite", is_flag=True, help="Replace existing output files.")
def plan(map_yaml, start, goal, pixels, planner, allow_outside, robot_radius, unknown, seed, time_limit, output,
         overlay, overlay_image, overwrite):
    """Plan a collision-free path on a map and report its length.

    Start and goal are map-frame metres (the frame of the YAML origin), or
    pixel column and row of the map image with --pixels.  Both snap to the
    centre of their cell.  Prints, per planner, the length (m), the planning
    time and the number of states explored (cells A* expanded, or vertices
    of the OMPL graph).  Every path is checked against the inflated map
    before it is reported.  Exit status 0 when a path is found, 1 when none
    is (the message says why: start or goal outside the map or in an
    obstacle, goal unreachable, no OMPL solution in time), 2 for bad usage.
    With --planner both, the paths found are written even when the other
    planner finds none (exit status 1, naming it).

    \b
    $ vinemap plan maps/sample.yaml --start 2.5 3.0 --goal 40.0 12.5
    $ vinemap plan maps/sample.yaml --start 2.5 3.0 --goal 40.0 12.5 --robot-radius 0.35 --planner both
    $ vinemap plan maps/sample.yaml --start 10 20 --goal 300 150 --pixels -o path.csv --overlay path.png
    $ vinemap plan maps/sample.yaml --start 2.5 3.0 --goal 40.0 12.5 --planner rrtstar --time 2 --seed 7
    """
    names = ("astar", "rrtconnect") if planner == "both" else (planner,)
    outputs, csv_paths = _plan_outputs(names, output, overlay, overlay_image, overwrite)
    occ = _read(map_yaml, allow_outside)
    meta = occ.metadata
    source = _source_image_path(occ) if overlay_image is not None else None
    _refuse_inputs_as_outputs(outputs, {"the map YAML": map_yaml, "the map image": map_yaml.parent / meta.image,
                                        "the source image": source, **_map_files(occ, map_yaml)})
    _refuse_map_folder_files(outputs, map_yaml, meta.image)
    if not pixels:
        _refuse_lonlat(occ, {"--start": start, "--goal": goal})

    free = free_space(occ.grid, robot_radius=robot_radius, resolution=meta.resolution, unknown=unknown)
    import logging

    log = logging.getLogger("vinemap")
    log.info("free space for a %g m robot (unknown cells as %s): %.1f%% of the cells", robot_radius, unknown,
             100.0 * free.mean())
    results, errors = [], []
    for name in names:
        try:
            results.append(plan_path(occ.grid, start, goal, resolution=meta.resolution, origin=meta.origin,
                                     robot_radius=robot_radius, planner=name, unknown=unknown, seed=seed,
                                     time_limit=time_limit, pixels=pixels, free=free))
        except NoPathError as exc:
            errors.append(f"{name}: {exc}" if len(names) > 1 else str(exc))
        else:
            log.info("%s: planned in %.3f s", name, results[-1].time_s)
    for r in results:
        states = "" if r.n_states is None else f"{r.n_states} states, "
        click.echo(f"{r.planner}: length {r.length_m:.3f} m, time {r.time_s:.3f} s, {states}"
                   f"{len(r.path_xy)} way points")
    if errors and not results:
        raise NoPathError("; ".join(errors))

    files = [(csv_paths[r.planner], _path_geojson(r, meta) if csv_paths[r.planner].suffix.lower() == ".geojson"
              else _csv_bytes(r.path_xy)) for r in results if r.planner in csv_paths]
    paths = {r.planner: r.path_xy for r in results}
    files += _overlay_files(occ, free, paths, overlay, overlay_image, source, robot_radius, unknown)
    if files:
        from .io.atomic import write_files_atomically

        for p in write_files_atomically(files, overwrite=overwrite):
            echo_path(p)
    if errors:  # with --planner both: the paths found are written above; the planner that failed says so
        raise NoPathError("; ".join(errors) + f" (the {', '.join(r.planner for r in results)} path is written)"
                          if files else "; ".join(errors))


# --------------------------------------------------------------------------- check
#: --rows without a file: the row file the map's YAML names
_FROM_YAML = Path("@the-map-yaml-s-row-file")


@click.command("check")
@click.argument("map_yaml", metavar="MAP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--pairs", type=BoundedInt(0, 10000), default=None,
              help="Random start/goal pairs in the largest free component (and as many across components). "
                   "Default: 10, or 0 with --rows (the corridors are the check there); at most 10000.")
@click.option("--planner", "planners", type=click.Choice(OMPL_PLANNERS), multiple=True,
              help="OMPL planner(s) checked against A* (repeatable; default rrtconnect).")
@click.option("--length-factor", type=float, default=1.5, show_default=True,
              callback=finite_float("--length-factor", min_value=1),
              help="Largest allowed OMPL / A* path length ratio.")
@click.option("--rows", "rows_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              is_flag=False, flag_value=_FROM_YAML, metavar="[ROWS.geojson]",
              help="Also plan along every corridor of the map's row file (build --rows; the one its YAML "
                   "names, or this file), entry to exit.")
@click.option("--route", "route_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              is_flag=False, flag_value=_FROM_YAML, metavar="[ROUTE.geojson]",
              help="Also check the map's route graph (build --rows; the one its YAML names, or this file): nav2 "
                   "loads it, every edge is free for --robot-radius, one piece where the map connects it, "
                   "corridor edges within 0.3 m of the row file's mid-lines.")
@click.option("--min-passable", type=float, default=0.9, show_default=True,
              callback=finite_float("--min-passable", min_value=0, max_value=1),
              help="With --rows: smallest share of passable corridors, and of corridors entered (both ends "
                   "reachable from the largest free area).")
@click.option("--corridor-factor", type=float, default=1.15, show_default=True,
              callback=finite_float("--corridor-factor", min_value=1),
              help="With --rows: a corridor is passable when A* joins its ends with a path at most this "
                   "times the mid-line's length.")
@click.option("--waypoints", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="FILE",
              help="CSV of map-frame points (x,y per line; a header line is allowed) that must all be free for "
                   "the robot and mutually reachable, e.g. the farmyard and each parcel's entry.")
@click.option("--min-largest-share", type=float, default=0.0, show_default=True,
              callback=finite_float("--min-largest-share", min_value=0, max_value=1),
              help="Smallest share of the free space that its largest component must hold (0: no requirement).")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object instead of the text report.")
@_common_options
def check(map_yaml, pairs, planners, length_factor, rows_path, route_path, min_passable, corridor_factor, waypoints,
          min_largest_share, as_json, allow_outside, robot_radius, unknown, seed, time_limit):
    """Check that a robot can plan on a map: A* and OMPL must agree.

    Reports the shares of free / occupied / unknown cells and the connected
    components of free space (after inflating obstacles by --robot-radius).
    Then, for --pairs random start/goal pairs in the largest component, grid
    A* and OMPL (RRTConnect unless --planner says otherwise) must both find a
    validated path, with the OMPL path at most --length-factor times the A*
    one (best of up to 5 seeded OMPL runs).  For pairs in different
    components both must find none.  The same --seed gives the same report.
    With --rows, A* also plans along every corridor of the row file, from
    its entry to its exit, on the map inflated by --robot-radius; at least
    --min-passable of them must be passable, and as many entered: both
    ends in the largest free area, so the robot can drive into the
    corridor from the rest of the map.  Exit status 0 when every
    requirement holds, 1 (with a one-line reason after the report) when one
    fails, 2 for bad usage.

    \b
    $ vinemap check maps/sample.yaml
    $ vinemap check maps/sample.yaml --rows --robot-radius 0.3      # the rows build --rows wrote
    $ vinemap check maps/sample.yaml --robot-radius 0.35 --pairs 50 --seed 3
    $ vinemap check maps/sample.yaml --unknown free --planner rrtconnect --planner bitstar --time 2
    $ vinemap check maps/sample.yaml --waypoints stops.csv --min-largest-share 0.9 --json
    """
    if rows_path is None:
        _refuse_corridor_options_without_rows()
    if pairs is None:
        pairs = 0 if rows_path is not None else 10
    occ = _read(map_yaml, allow_outside)
    meta = occ.metadata
    rows_path, route_path = _yaml_files(occ, map_yaml, rows_path, route_path)
    corridors = _read_corridors(rows_path, meta) if rows_path is not None else None
    stops = _read_waypoints(waypoints) if waypoints is not None else None
    route_doc = route_corridors = None
    if route_path is not None:
        route_path, route_doc, route_corridors = _read_route(occ, route_path, corridors)
    sources = {k: str(v) for k, v in (("map", map_yaml), ("waypoints", waypoints), ("rows", rows_path),
                                      ("route", route_path)) if v is not None}  # the files the report names
    from ._cli_common import progress_bar

    import logging

    planners = ("astar",) + (tuple(dict.fromkeys(planners)) or ("rrtconnect",))
    logging.getLogger("vinemap").info("checking %d pair(s) with %s and a %g m robot", pairs, ", ".join(planners),
                                      robot_radius)
    with progress_bar("checking pairs") as progress:
        report = check_navigability(occ.grid, resolution=meta.resolution, origin=meta.origin,
                                    robot_radius=robot_radius, pairs=pairs, seed=seed, unknown=unknown,
                                    length_factor=length_factor, planners=planners, time_limit=time_limit,
                                    progress=progress, waypoints=stops, corridors=corridors, route=route_doc,
                                    route_corridors=route_corridors, min_largest_share=min_largest_share,
                                    min_passable=min_passable, corridor_factor=corridor_factor, sources=sources)
    if as_json:
        import json

        click.echo(json.dumps(report.to_dict(), indent=1, allow_nan=False))
    else:
        click.echo(report.summary())
    failures = report.failures
    if failures:
        more = len(failures) - 1
        raise NavigabilityError(f"{map_yaml}: not navigable: {failures[0]}"
                                + (f" (and {more} more problem(s))" if more else ""))


def _refuse_corridor_options_without_rows() -> None:
    """--min-passable and --corridor-factor given without --rows are a usage error."""
    from click.core import ParameterSource

    ctx = click.get_current_context()
    given = [f"--{n.replace('_', '-')}" for n in ("min_passable", "corridor_factor")
             if ctx.get_parameter_source(n) == ParameterSource.COMMANDLINE]
    if given:
        raise click.BadParameter(f"{' and '.join(given)} need(s) --rows.", param_hint=given[0])


def _yaml_files(occ, map_yaml: Path, rows_path, route_path):
    """--rows and --route without a file: the row file and route graph the map's YAML names."""
    from .io.mapfile import map_files

    if rows_path == _FROM_YAML:
        rows_path = map_files(occ).get("rows_geojson")
        if rows_path is None:
            raise MapFormatError(f"{map_yaml}: the YAML names no row file (files: rows_geojson); build the map "
                                 f"with --rows or pass --rows ROWS.geojson")
    if route_path == _FROM_YAML:
        route_path = map_files(occ).get("route_geojson")
        if route_path is None:
            raise MapFormatError(f"{map_yaml}: the YAML names no route graph (files: route_geojson); build the map "
                                 f"with --rows or pass --route ROUTE.geojson")
    return rows_path, route_path


#: bound of a route graph file's size
MAX_ROUTE_BYTES = 256 * 1024 * 1024


def _read_route(occ, route_path: Path, corridors):
    """The route graph at ``route_path``: ``(path, GeoJSON document, corridors its corridor edges follow)``;
    the corridors are those --rows gave, else the row file the YAML names (None without one)."""
    from .io.mapfile import map_files
    from .io.vector import read_geojson

    files = map_files(occ)
    route_path, doc = read_geojson(route_path, what="route graph or coverage route", max_bytes=MAX_ROUTE_BYTES)
    if corridors is None and files.get("rows_geojson") is not None and files["rows_geojson"].is_file():
        corridors = _read_corridors(files["rows_geojson"], occ.metadata)
    return route_path, doc, corridors


#: bounds of a waypoints file (each waypoint costs a flood of its component)
MAX_WAYPOINT_BYTES, MAX_WAYPOINTS = 1 << 20, 10_000


def _read_waypoints(path: Path) -> np.ndarray:
    """(K, 2) map-frame points from a CSV of x,y lines (a header line such as "x,y" is allowed)."""
    from .errors import UsageError

    import stat

    try:
        st = path.stat()
        if not stat.S_ISREG(st.st_mode):  # a FIFO would hang, /dev/zero would never end
            raise VinemapError(f"{path}: not a regular file (a device, FIFO or socket), so not a waypoints file")
        if st.st_size > MAX_WAYPOINT_BYTES:
            raise VinemapError(f"{path}: {st.st_size} bytes, over the {MAX_WAYPOINT_BYTES}-byte limit for a "
                               f"waypoints file")
        with open(path, "rb") as fh:
            lines = fh.read(MAX_WAYPOINT_BYTES + 1).decode("utf-8").splitlines()
    except FileNotFoundError:
        raise VinemapError(f"{path}: no such waypoints file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise VinemapError(f"{path}: cannot read the waypoints file ({type(exc).__name__})") from None
    pts = []
    for n, line in enumerate(lines, start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = [p for p in text.replace(",", " ").split() if p]
        try:
            x, y = (float(v) for v in parts[:2])
            if len(parts) < 2 or not (np.isfinite(x) and np.isfinite(y)):
                raise ValueError
        except ValueError:
            if not pts and n == 1:
                continue  # a header line
            raise UsageError(f"{path}: line {n}: expected 'x,y' in map-frame metres, got {text[:60]!r}") from None
        pts.append((x, y))
        if len(pts) > MAX_WAYPOINTS:
            raise UsageError(f"{path}: more than {MAX_WAYPOINTS} waypoints")
    if not pts:
        raise UsageError(f"{path}: no waypoints (expected lines of 'x,y' in map-frame metres)")
    return np.asarray(pts, float)


COMMANDS = [plan, check]
