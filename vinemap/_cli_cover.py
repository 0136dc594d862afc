"""The ``vinemap cover`` subcommand: a coverage route over every corridor of a row map."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from ._cli_common import echo_path, finite_float
from .errors import MapFormatError, NavigabilityError, OutputExistsError

__all__ = ["cover", "COMMANDS"]

#: RGB colours of the legs in the picture
LEG_COLOURS = {"corridor": (0, 200, 255), "turn": (255, 150, 0), "transfer": (255, 0, 200)}
SHARP_COLOUR, START_COLOUR = (230, 0, 0), (0, 200, 0)
#: what -o BASE writes: BASE + suffix
OUTPUT_SUFFIXES = {"csv": ".csv", "geojson": ".geojson", "waypoints": ".waypoints.yaml", "png": ".png"}


def _outputs(base: Path) -> dict:
    name = base.name
    for suf in sorted(OUTPUT_SUFFIXES.values(), key=len, reverse=True):
        if name.endswith(suf) and len(name) > len(suf):
            name = name[: -len(suf)]
            break
    return {k: base.with_name(name + suf) for k, suf in OUTPUT_SUFFIXES.items()}


def _picture(occ, plan, robot_radius: float, unknown: str) -> np.ndarray:
    """The route over the map's source image (its YAML key source_image) or, without one, over the occupancy
    picture; a legend band below."""
    from ._cli_map import draw_disc, draw_polyline, map_to_px, no_go_picture, source_to_px
    from .io.image import read_tile
    from .plan import free_space
    from .render import legend_strip

    meta = occ.metadata
    src = meta.extras.get("source_image")
    path = None
    if isinstance(src, str) and src:
        path = Path(src) if Path(src).is_absolute() else Path(occ.yaml_path).parent / src
    if path is not None and path.is_file():
        base = read_tile(path).image
        to_px = source_to_px(meta, occ.grid.shape, base.shape)
        legend = []
    else:
        free = free_space(occ.grid, robot_radius=robot_radius, resolution=meta.resolution, unknown=unknown)
        base, legend = no_go_picture(occ.grid, free, unknown)
        to_px = map_to_px(occ.grid.shape, meta.resolution, meta.origin)
    h, w = base.shape[:2]
    scale = int(min(4, max(1, 1024 // max(h, w))))
    rgb = np.repeat(np.repeat(base, scale, axis=0), scale, axis=1) if scale > 1 else base.copy()
    width = max(1, round(max(h, w) * scale / 600))
    for leg in plan.legs:
        colour = SHARP_COLOUR if leg.sharp else LEG_COLOURS[leg.kind]
        draw_polyline(rgb, to_px(leg.xy) * scale, colour, width)
    p = np.floor(to_px(np.asarray([plan.start])) * scale).astype(np.int64)
    draw_disc(rgb, p[:, 0], p[:, 1], START_COLOUR, 3 * width + 1)
    items = legend + [("corridor", LEG_COLOURS["corridor"]), ("turn (Dubins / Reeds-Shepp)", LEG_COLOURS["turn"]),
                      ("transfer (A*)", LEG_COLOURS["transfer"]), ("transfer, heading jumps", SHARP_COLOUR),
                      ("start", START_COLOUR)]
    return np.concatenate([rgb, legend_strip(rgb.shape[1], items)], axis=0)


@click.command("cover")
@click.argument("map_yaml", metavar="MAP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--rows", "rows_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              metavar="ROWS.geojson", help="The row file whose corridors to drive (default: the one the YAML names).")
@click.option("--start", nargs=2, type=float, default=None, metavar="X Y", callback=finite_float("--start"),
              help="Start point, map-frame metres.  Default: the corridor end nearest the map's lower-left corner, "
                   "among the corridors of the free area that holds the most of them.")
@click.option("--return", "return_to_start", is_flag=True, help="End with a transfer back to the start.")
@click.option("--robot-radius", type=float, default=0.35, show_default=True,
              callback=finite_float("--robot-radius", min_value=0), help="Robot radius (m).")
@click.option("--turn-radius", type=float, default=1.5, show_default=True,
              callback=finite_float("--turn-radius", min_value=0, min_inclusive=False),
              help="The robot's smallest turning radius (m).")
@click.option("--turns", type=click.Choice(["dubins", "reeds-shepp"]), default="dubins", show_default=True,
              help="Headland turns forward only (Dubins) or with reversing (Reeds-Shepp: k-turns).")
@click.option("--unknown", type=click.Choice(["obstacle", "free"]), default="obstacle", show_default=True,
              help="Treat unknown cells as obstacles or as free space.")
@click.option("--min-coverage", type=float, default=0.95, show_default=True,
              callback=finite_float("--min-coverage", min_value=0, max_value=1),
              help="Exit status 1 when fewer of the row file's corridors are covered.")
@click.option("--allow-outside", is_flag=True, help="Read a map image that lies outside the YAML file's folder.")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="BASE",
              help="Write BASE.csv, BASE.geojson, BASE.waypoints.yaml and BASE.png (the route in the route graph's "
                   "frame, see the README).")
@click.option("--overwrite", is_flag=True, help="Replace existing output files.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as one JSON object.")
def cover(map_yaml, rows_path, start, return_to_start, robot_radius, turn_radius, turns, unknown, min_coverage,
          allow_outside, output, overwrite, as_json):
    """Plan a route that drives every corridor of a row map once.

    Corridors are ordered per parcel (skipping corridors where the turn
    radius is too large for a U-turn into the next one), joined by Dubins or
    Reeds-Shepp headland turns checked on the map inflated by
    --robot-radius, or by A* transfers where no turn is free.  Prints the
    corridors covered, the length, the share outside corridors and the
    lower bound.  Exit status 0, or 1 when under --min-coverage of the
    corridors are covered (the route is still written), 2 for bad usage.

    \b
    $ vinemap cover maps/rows/sample_tile.yaml
    $ vinemap cover maps/rows/sample_tile.yaml -o out/cover --turn-radius 2 --return
    $ vinemap cover maps/rows/sample_tile.yaml --turns reeds-shepp --json
    """
    import json

    from ._cli_map import named_map_files, read_corridors_map_frame, read_north_up, refuse_inputs_as_outputs, \
        refuse_map_folder_files
    from .cover import coverage_plan
    from .io.mapfile import map_files

    outs = _outputs(output) if output is not None else {}
    if not overwrite:
        for p in outs.values():
            if p.exists():
                raise OutputExistsError(f"{p}: output exists; pass --overwrite to replace it")
    occ = read_north_up(map_yaml, allow_outside)
    meta = occ.metadata
    if rows_path is None:
        rows_path = map_files(occ).get("rows_geojson")
        if rows_path is None:
            raise MapFormatError(f"{map_yaml}: the YAML names no row file (files: rows_geojson); build the map "
                                 f"with --rows or pass --rows ROWS.geojson")
    refuse_inputs_as_outputs(outs.values(), {"the map YAML": map_yaml, "the map image": map_yaml.parent / meta.image,
                                             "the row file": rows_path, **named_map_files(occ, map_yaml)})
    refuse_map_folder_files(outs.values(), map_yaml, meta.image)
    corridors = read_corridors_map_frame(rows_path, meta)  # a --local-frame map is shifted by its datum
    if not corridors:
        raise MapFormatError(f"{rows_path}: no corridors to cover")
    plan = coverage_plan(occ.grid, corridors, resolution=meta.resolution, origin=meta.origin,
                         robot_radius=robot_radius, turn_radius=turn_radius, start=start,
                         return_to_start=return_to_start, turns=turns, unknown=unknown)
    frame, offset = _frame(meta)
    report = dict(plan.to_dict(), map=str(map_yaml), rows=str(rows_path), frame=frame,
                  frame_origin=list(offset), min_coverage=min_coverage)
    written = _write(outs, occ, plan, frame, offset, robot_radius, unknown, overwrite) if outs else []
    c = report["corridors"]
    if as_json:
        click.echo(json.dumps(dict(report, files=[str(p) for p in written]), indent=1, allow_nan=False))
    else:
        _print(map_yaml, report, written)
    if c["coverage"] < min_coverage:
        raise NavigabilityError(f"{map_yaml}: {c['covered']}/{c['total']} corridors covered ({c['coverage']:.1%}), "
                                f"under --min-coverage {min_coverage:.0%}")


def _frame(meta) -> tuple[str, tuple]:
    """The frame the files are written in and its origin in the map frame (the route graph's, see the README)."""
    from .routes import ROUTE_FRAME

    if isinstance(meta.extras.get("datum"), dict):
        return "map", (0.0, 0.0)
    return ROUTE_FRAME, tuple(float(v) for v in meta.origin[:2])


def _write(outs: dict, occ, plan, frame: str, offset, robot_radius: float, unknown: str, overwrite: bool) -> list:
    """BASE.csv, BASE.geojson, BASE.waypoints.yaml and BASE.png, written atomically; their paths."""
    from .cover import coverage_csv, coverage_feature_collection, nav2_waypoints
    from .io.atomic import write_files_atomically
    from .io.image import encode_png
    from .io.vector import encode_geojson

    fc = coverage_feature_collection(plan, frame=frame, offset=offset, name=f"{outs['geojson'].stem}")
    files = [(outs["csv"], coverage_csv(plan, offset=offset)), (outs["geojson"], encode_geojson(fc)),
             (outs["waypoints"], nav2_waypoints(plan, frame=frame, offset=offset).encode()),
             (outs["png"], encode_png(_picture(occ, plan, robot_radius, unknown)))]
    return write_files_atomically(files, overwrite=overwrite)


def _print(map_yaml, report: dict, written: list) -> None:
    c = report["corridors"]
    click.echo(f"map: {map_yaml}")
    click.echo(f"corridors: {c['covered']}/{c['total']} covered ({c['coverage']:.1%}) for a "
               f"{report['robot_radius_m']:g} m robot, turn radius {report['turn_radius_m']:g} m "
               f"({report['turns']}); {c['covered']}/{c['drivable']} of those with a way for the robot "
               f"({c['drivable_coverage']:.1%})")
    ratio = f"{report['ratio']:.3f}" if report["ratio"] is not None else "-"
    click.echo(f"length: {report['length_m']:.1f} m ({report['outside_share']:.1%} outside corridors); lower "
               f"bound {report['lower_bound_m']:.1f} m; length / bound {ratio}")
    click.echo(f"legs: {report['legs']['corridor']} corridor, {report['legs']['turn']} turn, "
               f"{report['legs']['transfer']} transfer ({report['sharp_transfers']} with a heading jump)")
    for s in c["skipped"][:10]:
        click.echo(f"  not covered: parcel {s['parcel']} corridor {s['corridor']}: {s['reason']}")
    if len(c["skipped"]) > 10:
        click.echo(f"  ... and {len(c['skipped']) - 10} more (--json lists them all)")
    for p in written:
        echo_path(p)

COMMANDS = [cover]
