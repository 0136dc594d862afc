"""Map subcommands of the ``vinemap`` command line (``vinemap info``)."""

from __future__ import annotations

import json
from pathlib import Path

import click
import numpy as np

from .io.mapfile import read_map

__all__ = ["info", "COMMANDS"]


def _num(value: float) -> str:
    """A float for people: up to 10 significant digits, no exponent for map sizes."""
    return f"{value:.10g}"


def _summary(path: Path, allow_outside: bool) -> dict:
    m = read_map(path, allow_outside=allow_outside)
    meta = m.metadata
    cells = m.grid.size
    counts = {
        "free": int(np.count_nonzero(m.grid == 0)),
        "occupied": int(np.count_nonzero(m.grid == 100)),
        "unknown": int(np.count_nonzero(m.grid == -1)),
    }
    other = cells - sum(counts.values())
    xmin, ymin, xmax, ymax = m.bounds
    summary = {
        "map": str(path),
        "image": meta.image,
        "mode": meta.mode,
        "negate": meta.negate,
        "occupied_thresh": meta.occupied_thresh,
        "free_thresh": meta.free_thresh,
        "width": m.width,
        "height": m.height,
        "resolution": meta.resolution,
        "origin": list(meta.origin),
        "extent_m": [m.width * meta.resolution, m.height * meta.resolution],
        "bounds": {"xmin": xmin, "ymin": ymin, "xmax": xmax, "ymax": ymax},
        "shares": {k: (v / cells if cells else 0.0) for k, v in counts.items()},
        "crs": meta.extras.get("crs"),
        "datum": meta.extras.get("datum"),
    }
    if other:
        summary["shares"]["intermediate"] = other / cells  # scale / raw maps
    from .io.mapfile import map_files

    files = map_files(m)
    files.pop("image")
    summary["files"] = {k: v.name for k, v in files.items()}
    missing = [v.name for v in files.values() if not v.is_file()]
    if missing:
        summary["missing_files"] = missing
    return summary


def _sheet_index(path: Path):
    """The parsed sheet index (``build`` of a map larger than --sheet-size), or None for any other file."""
    import yaml

    from .io.mapfile import MAX_YAML_BYTES, check_yaml_shape

    try:
        if not path.is_file() or path.stat().st_size > MAX_YAML_BYTES:
            return None
        text = path.read_bytes()
    except OSError:
        return None
    if b"vinemap_sheets:" not in text:
        return None
    check_yaml_shape(str(path), text)
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return None
    return doc if isinstance(doc, dict) and doc.get("vinemap_sheets") == 1 else None


def _show_index(path: Path, doc: dict, as_json: bool) -> None:
    from .errors import MapFormatError

    sheets = doc.get("sheets")
    if not isinstance(sheets, list) or not all(isinstance(e, dict) and isinstance(e.get("yaml"), str)
                                               for e in sheets):
        raise MapFormatError(f"{path}: sheets: should be a list of {{yaml: NAME.yaml, ...}} entries")
    missing = [e["yaml"] for e in sheets if not (path.parent / e["yaml"]).is_file()]
    out = {"index": str(path), "sheets": len(sheets), "width": doc.get("width"), "height": doc.get("height"),
           "resolution": doc.get("resolution"), "origin": doc.get("origin"), "crs": doc.get("crs"),
           "sheet_size": doc.get("sheet_size"), "sheet_yamls": [e["yaml"] for e in sheets], "missing": missing}
    if as_json:
        click.echo(json.dumps(out, indent=2, default=str))
        return
    lines = [f"index:       {path} ({len(sheets)} sheets of at most {doc.get('sheet_size')} cells a side)",
             f"size:        {doc.get('width')} x {doc.get('height')} cells (width x height) at "
             f"{doc.get('resolution')!r} m/cell",
             f"origin:      {doc.get('origin')} (x, y, yaw of the whole map's lower-left corner)",
             f"crs:         {doc.get('crs') or '(none)'}"]
    for e in sheets:
        gone = " (missing)" if e["yaml"] in missing else ""
        lines.append(f"  {e['yaml']}: {e.get('width')} x {e.get('height')} cells, origin {e.get('origin')}{gone}")
    click.echo("\n".join(lines))
    if missing:
        raise MapFormatError(f"{path}: {len(missing)} sheet(s) missing: {', '.join(missing[:5])}")


@click.command("info")
@click.argument("map_yaml", metavar="MAP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
@click.option("--allow-outside", is_flag=True,
              help="Read an image that lies outside the YAML file's folder.")
def info(map_yaml: Path, as_json: bool, allow_outside: bool) -> None:
    """Describe a ROS map_server map: size, resolution, origin, extent, cell shares, CRS.

    Reads any map_server map (YAML + PGM/PNG) the way ROS 1 map_server and nav2
    humble load it.  Exit status 1 and a one-line error for a bad map.

    \b
    $ vinemap info maps/sample.yaml
    $ vinemap info maps/sample.yaml --json
    """
    index = _sheet_index(map_yaml)
    if index is not None:
        _show_index(map_yaml, index, as_json)
        return
    s = _summary(map_yaml, allow_outside)
    if as_json:
        click.echo(json.dumps(s, indent=2, default=str))
        return
    ox, oy, yaw = s["origin"]
    b = s["bounds"]
    ew, eh = s["extent_m"]
    lines = [
        f"map:         {s['map']}",
        f"image:       {s['image']} (mode {s['mode']}, negate {s['negate']}, "
        f"thresholds occupied {s['occupied_thresh']!r} / free {s['free_thresh']!r})",
        f"size:        {s['width']} x {s['height']} cells (width x height)",
        f"resolution:  {s['resolution']!r} m/cell",
        f"origin:      [{ox!r}, {oy!r}, {yaw!r}] (x, y, yaw of the lower-left corner)",
        f"extent:      {_num(ew)} x {_num(eh)} m "
        f"(x {_num(b['xmin'])} .. {_num(b['xmax'])}, y {_num(b['ymin'])} .. {_num(b['ymax'])})",
    ]
    for key, share in s["shares"].items():
        lines.append(f"{key + ':':<13}{100 * share:.1f} %")
    lines.append(f"crs:         {s['crs'] if s['crs'] is not None else '(none)'}")
    d = s["datum"]
    if isinstance(d, dict) and {"x", "y"} <= set(d):
        lines.append(f"datum:       ({_num(d['x'])}, {_num(d['y'])}) in {d.get('crs') or 'the CRS'}: a local frame "
                     f"(map x, y = CRS x, y - datum)")
    if s["files"]:
        lines.append("files:       (named by the YAML, beside it)")
    for key, name in s["files"].items():
        gone = " (missing)" if name in s.get("missing_files", ()) else ""
        lines.append(f"  {key + ':':<14}{name}{gone}")
    click.echo("\n".join(lines))


COMMANDS = [info]
