"""What the map commands share (``vinemap plan``, ``check``, ``cover``): reading a north-up map and its row file,
drawing over the map or its source image, and refusing outputs that would replace an input or a map's own files."""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .errors import MapFormatError

__all__ = ["read_north_up", "draw_disc", "draw_polyline", "no_go_picture", "map_to_px", "datum", "source_to_px",
           "named_map_files", "refuse_map_folder_files", "refuse_inputs_as_outputs", "read_corridors_map_frame"]


def read_north_up(map_yaml: Path, allow_outside: bool = False):
    """The map at ``map_yaml`` (:func:`vinemap.io.mapfile.read_map`); a map with a yaw is a MapFormatError."""
    from .io.mapfile import read_map

    occ = read_map(map_yaml, allow_outside=allow_outside)
    yaw = occ.metadata.origin[2]
    if yaw != 0:
        raise MapFormatError(f"{map_yaml}: origin yaw == {yaw:g}: vinemap plans on north-up maps only (costmaps "
                             f"and AMCL ignore yaw too); rebuild the map north-up")
    return occ


def draw_disc(rgb: np.ndarray, rows: np.ndarray, cols: np.ndarray, colour, radius: int) -> None:
    """Paint discs of *radius* pixels centred on integer pixel positions (clipped)."""
    h, w = rgb.shape[:2]
    d = np.arange(-radius, radius + 1)
    dr, dc = np.meshgrid(d, d, indexing="ij")
    keep = dr**2 + dc**2 <= radius**2 + radius  # a rounder small disc
    rr = (rows[:, None] + dr[keep][None, :]).ravel()
    cc = (cols[:, None] + dc[keep][None, :]).ravel()
    inside = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    rgb[rr[inside], cc[inside]] = colour


def draw_polyline(rgb: np.ndarray, pts: np.ndarray, colour, width: int) -> None:
    """Draw a polyline of (row, col) float pixel positions (pixel centres at .5)."""
    if len(pts) == 1:
        pts = np.vstack([pts, pts])
    seg = np.diff(pts, axis=0)
    n = np.maximum(1, np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / 0.25)).astype(np.int64)
    k = np.repeat(np.arange(len(n)), n)
    frac = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    samples = np.vstack([pts[k] + frac[:, None] * seg[k], pts[-1:]])
    px = np.unique(np.floor(samples).astype(np.int64), axis=0)
    draw_disc(rgb, px[:, 0], px[:, 1], colour, max(0, (width - 1) // 2))


def no_go_picture(grid: np.ndarray, free: np.ndarray, unknown: str) -> tuple[np.ndarray, list]:
    """The occupancy picture with the cells the robot's centre may not enter although the map calls them free
    (within the robot radius of an obstacle) tinted, and its legend entries."""
    from .render import INFLATED_COLOUR, occupancy_image

    rgb = occupancy_image(grid)
    margin = ~free & ((grid == 0) | ((grid < 0) & (unknown == "free")))
    rgb[margin] = INFLATED_COLOUR
    legend = [("occupied", (0, 0, 0)), ("free", (254, 254, 254)),
              (f"unknown ({'free' if unknown == 'free' else 'obstacle'})", (205, 205, 205)),
              ("free, within the robot radius of an obstacle", INFLATED_COLOUR)]
    return rgb, legend


def map_to_px(grid_shape, resolution, origin):
    """Map-frame metres -> (row, col) float pixel positions of the occupancy picture."""
    h = grid_shape[0]
    ox, oy = origin[0], origin[1]

    def to_px(xy):
        xy = np.asarray(xy, float)
        return np.column_stack([h - (xy[:, 1] - oy) / resolution, (xy[:, 0] - ox) / resolution])

    return to_px


def datum(meta) -> tuple[float, float]:
    """The CRS coordinates of the map frame's (0, 0) with build --local-frame (else (0, 0))."""
    d = meta.extras.get("datum")
    if isinstance(d, dict) and all(isinstance(d.get(k), (int, float)) and not isinstance(d.get(k), bool)
                                   for k in ("x", "y")):
        return float(d["x"]), float(d["y"])
    return 0.0, 0.0


def source_to_px(meta, grid_shape, image_shape):
    """Map-frame metres -> source-image pixels: via its `transform` extra, else by proportion."""
    t = meta.extras.get("transform")
    dx, dy = datum(meta)
    if isinstance(t, (list, tuple)) and len(t) == 6 and all(isinstance(v, (int, float)) for v in t):
        a, b, c, d, e, f = (float(v) for v in t)
        if b == 0 and d == 0 and a != 0 and e != 0:
            def to_px(xy):
                xy = np.asarray(xy, float) + [dx, dy]  # the transform is in the CRS
                return np.column_stack([(xy[:, 1] - f) / e, (xy[:, 0] - c) / a])

            return to_px
    h, w = grid_shape
    sy, sx = image_shape[0] / h, image_shape[1] / w
    base = map_to_px(grid_shape, meta.resolution, meta.origin)

    def to_px(xy):
        return base(xy) * [sy, sx]

    return to_px


def named_map_files(occ, map_yaml: Path) -> dict:
    """The files that make up a map besides its YAML and image, by what they are: every file its YAML names
    under ``files:`` (the rows GeoJSON, the pictures, the mosaic VRT)."""
    files = occ.metadata.extras.get("files")
    out = {}
    if isinstance(files, dict):
        for kind, name in files.items():
            if isinstance(name, str) and name:
                out[f"the map's {kind} file"] = map_yaml.parent / name
    return out


def refuse_map_folder_files(outputs, map_yaml: Path, image: str) -> None:
    """Outputs that would replace vinemap's own files (a folder's lock, a map's pending record) or a file of
    the map's generation (``NAME.TAG*`` beside a tagged ``NAME.TAG.pgm``, its sidecars included) are usage
    errors, even with --overwrite."""
    import os
    import re

    from .io.atomic import LOCK_NAME, TAG_DIGITS

    m = re.fullmatch(rf"(.+\.[0-9a-f]{{{TAG_DIGITS}}})\.pgm", Path(image).name)
    folder = os.path.realpath(map_yaml.parent / Path(image).parent)
    for out in outputs:
        name = Path(out).name
        if name == LOCK_NAME or ".vinemap-pending" in name:
            raise click.BadParameter(f"{out} is vinemap's own bookkeeping file; write the output elsewhere.")
        if m and os.path.realpath(Path(out).parent) == folder and name.startswith(m.group(1)):
            raise click.BadParameter(f"{out} is a file of the map {map_yaml} (its generation "
                                     f"{m.group(1)}); write the output elsewhere.")


def refuse_inputs_as_outputs(outputs, inputs: dict) -> None:
    """An output path that is one of the command's inputs is a usage error (even with --overwrite)."""
    import os

    for out in outputs:
        for what, path in inputs.items():
            if path is None or not Path(out).exists() or not Path(path).exists():
                continue
            if os.path.samefile(out, path):
                raise click.BadParameter(f"{out} is {what} this command reads; write the output elsewhere.")


def read_corridors_map_frame(rows_path: Path, meta) -> list[dict]:
    """The row file's corridors, shifted into the map frame (the file is in the CRS; a --local-frame map is
    shifted by its datum)."""
    from .io.vector import read_corridors

    corridors = read_corridors(rows_path)
    dx, dy = datum(meta)
    for cor in corridors:
        cor["xy"] = cor["xy"] - [dx, dy]
    return corridors
