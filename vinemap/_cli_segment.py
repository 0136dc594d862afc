"""``vinemap train | segment | evaluate | build``: thin click functions."""

from __future__ import annotations

import contextlib
import json
from dataclasses import replace
from pathlib import Path

import click

from ._cli_common import BoundedInt, cpu_count, echo_path, finite_float, progress_bar
from .errors import OutputExistsError, UsageError, VinemapError
from .io.atomic import check_writable_dir, write_files_atomically
from .io.image import read_mask, read_tile
from .io.model import load_model, save_model

__all__ = ["COMMANDS"]

# ---------------------------------------------------------------- shared options
model_option = click.option(
    "--model", "model_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
    help="Model file (.npz), or a shipped model by name: vineyard-2class, vineyard-4class (default of segment: "
         "vineyard-2class; of build and evaluate: the traversability map, see build --help).")
overwrite_option = click.option("--overwrite", is_flag=True, help="Replace existing output files.")
gsd_option = click.option(
    "--resolution", type=float, default=None, callback=finite_float("--resolution", min_value=0, min_inclusive=False),
    help="Ground sampling distance of the tile in m/px (overrides its GeoTIFF / world file).")
tile_argument = click.argument("tile", type=click.Path(path_type=Path))
def _shipped_maps_dir() -> Path | None:
    """This source checkout's own ``maps/`` (the shipped sample maps), or None for an installed package."""
    root = Path(__file__).resolve().parent.parent
    try:
        if 'name = "vinemap-robotics"' in (root / "pyproject.toml").read_text(errors="replace"):
            return root / "maps"
    except OSError:
        pass
    return None


def _check_default_out_dir(value) -> None:
    """Refuse the default ``-o maps`` where it is this checkout's shipped maps/ (run from the repository root)."""
    import click.core

    ctx = click.get_current_context()
    if ctx.get_parameter_source("out_dir") is click.core.ParameterSource.DEFAULT:
        shipped = _shipped_maps_dir()
        if shipped is not None and Path(value).resolve() == shipped.resolve():
            raise click.BadParameter(f"the default output folder maps/ is this repository's shipped maps/ "
                                     f"({shipped}); write elsewhere with -o DIR (or pass -o maps to rebuild the "
                                     f"shipped maps)", param_hint="-o")


output_dir_option = click.option(
    "-o", "--output", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=Path("maps"),
    show_default=True, help="Output folder.")
name_option = click.option("--name", default=None, help="Output file prefix (default: the tile's name).")
jobs_option = click.option(
    "-j", "--jobs", type=BoundedInt(1, lambda: max(8, 4 * cpu_count()),
                                    lambda: f" (this process may use {cpu_count()} CPUs; more threads than 4 a CPU "
                                            f"only cost memory)"), default=None,
    help="Threads (default: every CPU this process may use; at most 4 per CPU). The results do not depend on it.")


@contextlib.contextmanager
def _use_jobs(jobs: int | None):
    """Cap OpenCV's own threads (smoothing, PNG encoding) too while a command runs with --jobs."""
    if jobs is None:
        yield
        return
    import cv2

    before = cv2.getNumThreads()
    cv2.setNumThreads(jobs)
    try:
        yield
    finally:
        cv2.setNumThreads(before)


@contextlib.contextmanager
def _client(scheduler, workers):
    """A dask client with --scheduler/--workers, else None."""
    if scheduler is None and workers is None:
        yield None
        return
    from .blocks import dask_client

    with dask_client(scheduler, workers) as client:
        yield client


def _log_segmented(tile, t, model) -> None:
    import logging

    logging.getLogger("vinemap").info("%s: segmented %d x %d px with the %d-class model (%d support vectors)",
                                      tile, t.width, t.height, len(model.classes),
                                      model.svm.support_vectors.shape[0])


def _tile_name(path: Path) -> str:
    return path.stem or "tile"


def _output_name(name: str | None, tile: Path) -> str:
    """The output prefix: a plain file name (no folders), else a usage error."""
    if name is None:
        return _tile_name(tile)
    if not name or "/" in name or "\\" in name or name in (".", "..") or name.startswith("."):
        raise click.BadParameter(f"--name == {name!r}, must be a plain file name (no folders, not hidden); "
                                 f"use -o for the folder", param_hint="--name")
    return name


def _refuse_existing(paths, overwrite: bool) -> None:
    if overwrite:
        return
    for p in paths:
        if Path(p).exists():
            raise OutputExistsError(f"{p}: output exists; pass --overwrite to replace it")


# ---------------------------------------------------------------- train
def _map_models(model_path, vineyard_only: bool):
    """(SVM model, traversability stage or None) for build/evaluate.

    Default: the shipped 2-class SVM and traversability stage; --vineyard-only:
    the shipped 2-class model's vineyard map; --model: that model, mapped by
    its classes.
    """
    if vineyard_only:
        if model_path is not None:
            raise UsageError("--vineyard-only uses the shipped 2-class model; give --model or --vineyard-only, "
                             "not both")
        return load_model(None, n_classes=2), None
    if model_path is not None:
        return load_model(model_path), None
    from .traversability import load_traversability

    return load_model(None, n_classes=2), load_traversability()


vineyard_only_option = click.option(
    "--vineyard-only", is_flag=True,
    help="The vineyard map of the shipped 2-class model (vineyard occupied, everything else free) instead of "
         "the default traversability map (vines and trees occupied, tracks and open land free).")
tolerance_option = click.option(
    "--tolerance", type=float, default=2.0, show_default=True,
    callback=finite_float("--tolerance", min_value=0, min_inclusive=False),
    help="Boundary tolerance of the map scores (m).")


def _parse_pair(value: str) -> tuple[Path, Path]:
    if ":" not in value:
        raise click.BadParameter(f"{value!r}: expected TILE:MASK")
    tile, mask = value.rsplit(":", 1)
    return Path(tile), Path(mask)


@click.command("train")
@click.argument("pairs", nargs=-1, required=True, metavar="TILE:MASK...")
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), required=True,
              help="Model file to write (.npz).")
@click.option("--descriptor", type=click.Choice(["by-colour", "plus-colour"]), default="by-colour", show_default=True)
@click.option("--classes", "n_classes", type=click.Choice(["2", "4"]), default="2", show_default=True)
@click.option("--window", "windows", type=BoundedInt(8, 512), multiple=True,
              help="Descriptor window in px (repeat for several scales). Default: 48.")
@click.option("--stride", type=BoundedInt(1, 4096), default=16, show_default=True, help="Block spacing (px).")
@click.option("--purity", type=float, default=0.75, show_default=True,
              callback=finite_float("--purity", min_value=0.5, max_value=1.0),
              help="Share of a block's labelled pixels that must have its class.")
@click.option("--max-per-class", type=BoundedInt(10, 1_000_000), default=600, show_default=True,
              help="Blocks per class and tile at most.")
@click.option("--C", "C", type=float, default=None, callback=finite_float("--C", min_value=0, min_inclusive=False),
              help="SVM C (default: chosen by leave-one-tile-out).")
@click.option("--gamma", type=float, default=None,
              callback=finite_float("--gamma", min_value=0, min_inclusive=False),
              help="RBF gamma (default: chosen by leave-one-tile-out).")
@click.option("--smooth", type=float, default=16.0, show_default=True,
              callback=finite_float("--smooth", min_value=0, max_value=64),
              help="Gaussian smoothing of the decision maps (px, at most 64).")
@click.option("--seed", type=BoundedInt(), default=0, show_default=True)
@overwrite_option
def train(pairs, output, descriptor, n_classes, windows, stride, purity, max_per_class, C, gamma, smooth, seed,
          overwrite):
    """Train a segmentation model on tiles with label masks.

    Masks: 8-bit PNG, 0 other, 1 vineyard, 2 trees, 3 road, 4 structure
    (trained as other: the SVM has no structure class), 255 void (ignored).
    C and gamma are chosen by leave-one-tile-out cross-validation when not given.
    Every tile is first normalised onto the training tiles' mean light (per
    band, a gain that takes its 90th percentile onto theirs); the model keeps
    that reference and normalises every raster it segments the same way.

    \b
    $ vinemap train a.png:a_mask.png b.png:b_mask.png c.png:c_mask.png -o model.npz
    $ vinemap train a.png:a_mask.png b.png:b_mask.png --classes 4 --window 64 -o model4.npz
    """
    from .descriptors import pixel_bins
    from .training import TrainingTile, train_model

    parsed = [_parse_pair(p) for p in pairs]
    if output.exists() and not overwrite:
        raise UsageError(f"{output}: output exists; pass --overwrite to replace it")
    check_writable_dir(output.parent, create=False)
    from .photometric import band_log_quantiles, normalise_image, reference_of

    read, gsds = [], set()
    for tpath, mpath in parsed:
        tile = read_tile(tpath)
        mask = read_mask(mpath, tile.image.shape[:2])
        mask = mask.copy()
        mask[~tile.valid] = 255
        read.append((tpath, tile, mask))
        gsds.add(round(tile.gsd, 6) if tile.gsd else None)
    quantiles = [band_log_quantiles(t) for _, t, _ in read]
    if any(q is None for q in quantiles):
        raise UsageError(f"{read[quantiles.index(None)][0]}: no valid pixels to train on")
    ref = reference_of(quantiles)  # the model normalises every raster onto the training tiles' light
    tiles = [TrainingTile(_tile_name(p), pixel_bins(normalise_image(t.image, t.valid, ref), descriptor), m)
             for p, t, m in read]
    del read
    gsds.discard(None)
    if len(gsds) > 1:
        raise UsageError(f"training tiles have different resolutions {sorted(gsds)} m/px; resample them first")
    gsd = gsds.pop() if gsds else 0.25
    wins = tuple(windows) or (48,)
    small = [t.name for t in tiles if min(t.mask.shape) < max(wins)]
    if small:
        raise UsageError(f"tiles {small} are smaller than the {max(wins)} px window")
    try:
        model, report = train_model(tiles, descriptor=descriptor, n_classes=int(n_classes), windows=wins, gsd=gsd,
                                    stride=stride, purity=purity, max_per_class=max_per_class, C=C, gamma=gamma,
                                    smooth_sigma=smooth, seed=seed, photometric=ref)
    except ValueError as exc:  # no blocks of a class, a single class, ...
        raise UsageError(f"cannot train: {exc}") from None
    save_model(model, output, overwrite=overwrite)
    click.echo(_block_table(report), err=True)
    echo_path(output)


def _block_table(report: dict) -> str:
    labels = report["test_confusion"]["labels"]
    M = report["test_confusion"]["matrix"]
    lines = ["class      blocks  train  test  | test blocks classified as: " + " ".join(f"{n:>8}" for n in labels)]
    for i, name in enumerate(labels):
        b = report["blocks"][name]
        acc = M[i][i] / max(1, sum(M[i]))
        lines.append(f"{name:<10} {b['total']:>6} {b['train']:>6} {b['test']:>5}  | " + " " * 27
                     + " ".join(f"{v:>8}" for v in M[i]) + f"   {acc:6.1%}")
    lines.append(f"held-out block accuracy: {report['test_accuracy']:.1%}")
    return "\n".join(lines)


# ---------------------------------------------------------------- segment
@click.command("segment")
@tile_argument
@model_option
@output_dir_option
@name_option
@gsd_option
@jobs_option
@overwrite_option
def segment(tile, model_path, out_dir, name, resolution, jobs, overwrite):
    """Per-pixel vineyard probability and class maps of a tile, as PNG pictures.

    Writes NAME_vineyard.png (heatmap, blue low -> yellow -> red high),
    NAME_classes.png (obstacle classes dark: purple vineyard, dark green trees;
    free classes light: amber road, light grey other) and
    NAME_overlay.png (class map over the tile).

    \b
    $ vinemap segment tile.png -o out/
    $ vinemap segment ortho.tif --model vineyard-4class -o out/
    """
    from .pipeline import segment_tile, segmentation_pngs

    _check_default_out_dir(out_dir)
    name = _output_name(name, tile)
    model = load_model(model_path)
    t = read_tile(tile)
    out_dir = check_writable_dir(out_dir, create=False)
    targets = {k: out_dir / f"{name}_{k}.png" for k in ("vineyard", "classes", "overlay")}
    _refuse_existing(targets.values(), overwrite)
    if not t.valid.any():
        raise VinemapError(f"{tile}: no valid pixels (all no-data or fully transparent)")
    with _use_jobs(jobs), progress_bar(f"segmenting {tile.name}") as progress:
        from .photometric import normalised_source

        t = normalised_source(t, model)  # as the model reads it (the pictures show it too, as build's)
        seg = segment_tile(t, model, gsd=resolution, n_jobs=jobs, progress=progress, normalise=False)
        _log_segmented(tile, t, model)
        pngs = segmentation_pngs(t, seg, n_jobs=jobs)
    files = [(targets[k], v) for k, v in pngs.items()]
    for p in write_files_atomically(files, overwrite=overwrite):
        echo_path(p)


# ---------------------------------------------------------------- evaluate
@click.command("evaluate")
@tile_argument
@click.argument("mask", type=click.Path(path_type=Path))
@model_option
@gsd_option
@jobs_option
@click.option("--rows-truth", type=click.Path(dir_okay=False, path_type=Path), default=None, metavar="NAME.rows.json",
              help="Also build the row-level map (build --rows, default options) and score it against these "
                   "hand-drawn row centrelines.")
@vineyard_only_option
@tolerance_option
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def evaluate(tile, mask, model_path, resolution, jobs, rows_truth, vineyard_only, tolerance, as_json):
    """Score a model on a tile with a label mask (every non-void pixel).

    MASK: an 8-bit PNG the size of the tile, 0 other, 1 vineyard, 2 trees,
    3 road, 4 structure (buildings, water, machinery), 255 void (not scored).

    Prints the confusion matrix, overall pixel accuracy, per-class TP / FP /
    FN, precision (the paper's per-class "accuracy", TP/(TP+FP)), recall and
    F1, and the 2-class view vineyard vs rest.

    It also builds the map exactly as ``vinemap build`` does with the same
    model options and scores its cells (key ``map`` in --json), unknown
    counted as wrong: vineyard_occupied, trees_occupied,
    structure_occupied, roads_free, other_free (shares of the mask's cells
    of each class; null where the mask has none), and boundary_f (with
    precision and recall): the edges of occupied cells against the edges of
    the mask's vineyard, trees and structures, within --tolerance metres
    (boundary_f_vineyard: against vineyard edges alone).

    With --rows-truth it builds the row-level map as ``build --rows`` does
    and scores it (key ``rows`` in --json): per labelled parcel the azimuth
    and spacing error; pooled, the row hit (share of labelled centreline
    points every 0.25 m with an occupied cell within 0.5 m), corridor free
    (share of mid-line points between adjacent labelled rows on free cells)
    and corridor passable (share of those mid-lines that A* with a 0.3 m
    robot, unknown blocked, follows end to end within 1.15 x their length);
    and the share of labelled parcels over 1000 m2 with a measured pattern.

    \b
    $ vinemap evaluate tile.png tile_mask.png
    $ vinemap evaluate tile.tif tile_mask.png --rows-truth tile.rows.json --json
    $ vinemap evaluate tile.png tile_mask.png --model vineyard-4class --json
    """
    from .evaluate import score_labels, score_map
    from .pipeline import MapOptions, build_map, segment_tile

    model, fusion = _map_models(model_path, vineyard_only)
    t = read_tile(tile)
    truth = read_mask(mask, t.image.shape[:2])
    rows_doc = None
    if rows_truth is not None:
        from .rows import read_rows_truth

        rows_doc = read_rows_truth(rows_truth)
    with _use_jobs(jobs), progress_bar(f"segmenting {tile.name}") as progress:
        seg = segment_tile(t, model, gsd=resolution, n_jobs=jobs, progress=progress)  # normalised as build does
        _log_segmented(tile, t, model)
    result = score_labels(truth, seg.labels, seg.classes)
    if result["pixels"] == 0:
        raise VinemapError(f"{mask}: no pixels to score (the mask is all void, or the tile all no-data)")
    with _use_jobs(jobs):
        built = build_map(t, model, MapOptions(resolution=resolution), gsd=resolution, n_jobs=jobs,
                          traversability=fusion)
    result["map"] = score_map(built.grid, truth, resolution=built.metadata.resolution, tolerance_m=tolerance)
    result["map"]["kind"] = "vineyard" if fusion is None else "traversability"
    if rows_doc is not None:
        from .rows import RowOptions, score_rows

        with _use_jobs(jobs):
            built = build_map(t, model, MapOptions(resolution=resolution), gsd=resolution, n_jobs=jobs,
                              rows=RowOptions(), traversability=fusion)
        result["rows"] = score_rows(built.rows, rows_doc, resolution=built.metadata.resolution, mask=truth,
                                    grid=built.grid)  # the map build --rows writes
    if as_json:
        click.echo(json.dumps(result, indent=1))
        return
    labels = result["confusion"]["labels"]
    click.echo(f"pixels scored: {result['pixels']}   pixel accuracy: {result['accuracy']:.4f}")
    click.echo("confusion (rows: truth, columns: predicted)")
    click.echo(" " * 10 + "".join(f"{n:>11}" for n in labels))
    for n, row in zip(labels, result["confusion"]["matrix"]):
        click.echo(f"{n:<10}" + "".join(f"{v:>11}" for v in row))
    click.echo(f"{'class':<10}{'TP':>11}{'FP':>11}{'FN':>11}{'precision':>11}{'recall':>9}{'F1':>8}")
    for n, c in result["classes"].items():
        click.echo(f"{n:<10}{c['tp']:>11}{c['fp']:>11}{c['fn']:>11}{c['precision']:>11.3f}{c['recall']:>9.3f}"
                   f"{c['f1']:>8.3f}")
    v = result["vineyard"]
    click.echo(f"vineyard vs rest: accuracy {v['accuracy']:.4f}  precision {v['precision']:.3f}  "
               f"recall {v['recall']:.3f}  F1 {v['f1']:.3f}")
    mp = result["map"]

    def share(key):
        return "n/a" if mp[key] is None else f"{mp[key]:.3f}"

    click.echo(f"map ({mp['kind']}, unknown counted wrong): vineyard occupied {share('vineyard_occupied')}, trees "
               f"occupied {share('trees_occupied')}, structures occupied {share('structure_occupied')}, roads "
               f"free {share('roads_free')}, other free "
               f"{share('other_free')}, boundary F at {tolerance:g} m {mp['boundary_f']:.3f}")
    if "rows" in result:
        r = result["rows"]

        def pct(key):
            return "n/a" if r[key] is None else f"{r[key]:.3f}"

        def deg(v):
            return "n/a" if v is None else ("inf" if v == float("inf") else f"{v:.2f}")

        click.echo(f"rows: {r['n_detected']}/{r['n_parcels']} labelled parcels measured; median azimuth error "
                   f"{deg(r['median_azimuth_error_deg'])} deg, median spacing error "
                   f"{deg(None if r['median_spacing_error'] is None else 100 * r['median_spacing_error'])} %")
        click.echo(f"rows: row hit {pct('row_hit')} ({r['row_points']} points), corridor free {pct('corridor_free')}, "
                   f"corridor passable {pct('corridor_passable')}, entered {pct('corridor_entered')} "
                   f"({r['corridors']} corridors), parcels over "
                   f"1000 m2 with a measured pattern {pct('pattern_area_share')} of their area")


# ---------------------------------------------------------------- build
@click.command("build")
@click.argument("tiles", nargs=-1, required=True, type=click.Path(path_type=Path), metavar="TILE...")
@model_option
@output_dir_option
@name_option
@click.option("--occupied-thresh", type=float, default=0.65, show_default=True,
              callback=finite_float("--occupied-thresh", min_value=0, max_value=1),
              help="Vineyard probability at or above which a cell is occupied (2-class model).")
@click.option("--free-thresh", type=float, default=0.196, show_default=True,
              callback=finite_float("--free-thresh", min_value=0, max_value=1),
              help="Vineyard probability at or below which a cell is free (2-class model).")
@click.option("--min-area", type=float, default=1.0, show_default=True,
              callback=finite_float("--min-area", min_value=0),
              help="Remove obstacle specks and free holes smaller than this (m^2).")
@gsd_option
@click.option("--origin", type=float, nargs=2, default=None, callback=finite_float("--origin"),
              metavar="X Y", help="Map-frame position of the tile's lower-left corner (m).")
@click.option("--map-resolution", type=float, default=None,
              callback=finite_float("--map-resolution", min_value=0, min_inclusive=False),
              help="Write a coarser grid (a whole multiple of the tile's m/px); an occupied fine cell "
                   "keeps its coarse cell occupied.")
@click.option("--occupied-classes", default="vineyard,trees", show_default=True,
              help="4-class model: classes that are obstacles.")
@click.option("--free-classes", default="road,other", show_default=True,
              help="4-class model: classes that are traversable.")
@click.option("--min-confidence", type=float, default=0.5, show_default=True,
              callback=finite_float("--min-confidence", min_value=0, max_value=1),
              help="4-class model: pixels whose top class probability is lower are unknown.")
@click.option("--crs", "crs", default=None, metavar="CRS",
              help="The CRS of --origin, or of a bare image's --resolution/--origin (e.g. EPSG:25830); "
                   "written to the YAML.")
@click.option("--reproject", default=None, metavar="CRS|utm",
              help="Warp a GeoTIFF/VRT in another CRS (degrees, Web Mercator) to this projected CRS in "
                   "metres on the fly (GDAL, bilinear); 'utm': the UTM zone of the tile's centre.")
@click.option("--sheet-size", type=BoundedInt(1, 32767, " cells (nav2's limit)"), default=16384, show_default=True, metavar="CELLS",
              help="A map wider or taller than this is written as sheets NAME_rIcJ of at most CELLS a side, "
                   "with an index NAME_sheets.yaml (nav2 loads at most 32767).")
@click.option("--gis", is_flag=True,
              help="Also write Cloud-Optimized GeoTIFFs (vineyard/obstacle probability, classes, occupancy) "
                   "and the vineyard parcels as GeoJSON polygons, for QGIS.")
@click.option("--local-frame", is_flag=True,
              help="Map origin (0, 0) at the map's lower-left corner, with that corner's CRS coordinates "
                   "recorded in the YAML as `datum` (for a local map frame, e.g. robot_localization's "
                   "navsat_transform): map-frame x, y = CRS x, y - datum.")
@click.option("--rows", "with_rows", is_flag=True,
              help="Row-level map: vine rows occupied, inter-row corridors free; also writes "
                   "NAME.TAG_rows.geojson (parcels, rows, corridors) and NAME.TAG_rows.png.")
@vineyard_only_option
@click.option("--block-size", type=BoundedInt(512, 32768), default=3072, show_default=True, metavar="PX",
              help="Rasters larger than this are built in blocks of PX x PX pixels (a multiple of 512) with "
                   "halos; one block's window is in memory at a time (about 0.7 GB for 3072).")
@click.option("--workers", type=BoundedInt(1, lambda: max(4, 2 * cpu_count()),
                                          lambda: f" (this process may use {cpu_count()} CPUs; more workers than "
                                                  f"2 a CPU only cost memory, about 0.2 GB each)"),
              default=None, metavar="N",
              help="Build the blocks on a local dask cluster of N worker processes (needs the [dask] extra; at "
                   "most 2 per CPU).")
@click.option("--scheduler", default=None, metavar="ADDRESS",
              help="Build the blocks on the dask.distributed cluster at ADDRESS (e.g. tcp://head:8786); the "
                   "rasters must be at the same paths on every worker.")
@click.option("--row-width", type=float, default=None,
              callback=finite_float("--row-width", min_value=0, min_inclusive=False),
              help="With --rows: width of the occupied band of a vine row (m; default: measured from the image).")
@click.option("--robot-radius", "route_radius", type=float, default=None,
              callback=finite_float("--robot-radius", min_value=0),
              help="With --rows: radius (m) of the robot the route graph NAME.TAG_route.geojson is drivable for "
                   "[default: 0.35].")
@jobs_option
@overwrite_option
def build(tiles, model_path, out_dir, name, occupied_thresh, free_thresh, min_area, resolution, origin,
          map_resolution, occupied_classes, free_classes, min_confidence, crs, reproject, sheet_size, gis, local_frame, with_rows,
          vineyard_only, block_size, workers, scheduler,
          row_width, route_radius, jobs, overwrite):
    """Segment a tile and write a ROS map_server map (NAME.yaml + NAME.TAG.pgm) and pictures.

    The default map is a traversability map: vines and trees are occupied
    (PGM 0), tracks, roads and open land free (254), no-data unknown (205).
    It fuses the shipped SVM's vineyard probability with local colour,
    dark-plant and row-periodicity cues on 1 m cells (NAME.TAG_obstacles.png
    shows the obstacle probability).  With --vineyard-only, or a --model, the
    map comes from the model alone: a 2-class model's vineyard probability
    >= --occupied-thresh is occupied, <= --free-thresh free, in between
    unknown; a 4-class model's --occupied-classes / --free-classes.
    Resolution and origin come from the GeoTIFF transform, or a world file
    (.pgw/.jgw/.wld) beside a PNG/JPEG, or --resolution/--origin; the origin is
    the raster's lower-left corner in its CRS, yaw 0.  The YAML keeps `crs` and
    `transform` so GNSS/UTM positions can be tied to the map frame.  TAG is
    8 hex digits naming the map's generation: the YAML is written last and
    names every file (`vinemap info` lists them), so a folder never holds
    half of a map.

    With --rows the vineyard becomes vine rows (occupied) and the corridors
    between them (free), measured from the image's row pattern; parcels whose
    pattern cannot be measured stay whole obstacles.  NAME.TAG_rows.geojson holds
    the parcels (pattern, azimuth, spacing), row centrelines and corridor
    mid-lines in the raster's CRS.

    \b
    Several tiles, a folder of tiles or a GDAL VRT are one mosaic (north-up
    tiles of one CRS and pixel size on one pixel grid): the map is that of
    the single raster they make, cell for cell, and its VRT is written beside
    it (NAME.TAG_mosaic.vrt, the map's source_image).

    Rasters larger than --block-size are built block by block (in memory:
    one block's window, the grid and the pictures); --workers N or
    --scheduler ADDRESS build the blocks as tasks on a dask.distributed
    cluster, with the bytes of a run in one process.

    \b
    $ vinemap build tile.png                       # -> maps/tile.yaml, maps/tile.TAG.pgm, pictures
    $ vinemap build tile.tif --rows                # row-level map + its rows GeoJSON
    $ vinemap build west.tif east.tif --name estate   # one map of both sheets
    $ vinemap build sheets/ --name estate          # every raster in the folder
    $ vinemap build mosaic.vrt
    $ vinemap build sheets/ --name region --workers 4   # a local dask cluster of 4 processes
    $ vinemap build ortho.tif -o maps/ --map-resolution 0.5
    $ vinemap build tile.png --model vineyard-4class --occupied-classes vineyard,trees
    """
    _check_default_out_dir(out_dir)
    from .io.image import open_raster
    from .pipeline import MapOptions, build_map, check_map_options, write_build_outputs

    if free_thresh >= occupied_thresh:
        raise click.BadParameter(f"--free-thresh == {free_thresh}, must be < --occupied-thresh ({occupied_thresh}).",
                                 param_hint="--free-thresh")
    opts = MapOptions(occupied_thresh=occupied_thresh, free_thresh=free_thresh, min_area=min_area,
                      resolution=resolution, origin=tuple(origin) if origin else None, local_frame=local_frame,
                      map_resolution=map_resolution,
                      occupied_classes=tuple(c.strip() for c in occupied_classes.split(",") if c.strip()),
                      free_classes=tuple(c.strip() for c in free_classes.split(",") if c.strip()),
                      min_confidence=min_confidence, gis=gis, sheet_size=sheet_size)
    from .io.crs import parse_crs

    if crs is not None:
        opts = replace(opts, crs=parse_crs(crs, "--crs"))
    if reproject is not None and reproject.lower() != "utm":
        reproject = parse_crs(reproject, "--reproject")
        from .io.crs import crs_problem

        problem = crs_problem(reproject)
        if problem:
            raise click.BadParameter(f"--reproject {reproject} {problem}; pick a projected CRS in metres",
                                     param_hint="--reproject")
    if reproject is not None and (origin or resolution is not None or crs is not None):
        raise click.BadParameter("--reproject takes the georeference from the warped raster; drop --origin, "
                                 "--resolution and --crs", param_hint="--reproject")
    if row_width is not None and not with_rows:
        raise click.BadParameter("--row-width needs --rows.", param_hint="--row-width")
    if route_radius is not None and not with_rows:
        raise click.BadParameter("--robot-radius needs --rows (it sizes the route graph).", param_hint="--robot-radius")
    if block_size < 512 or block_size % 512:
        raise click.BadParameter(f"--block-size == {block_size}, must be a positive multiple of 512 px.",
                                 param_hint="--block-size")
    if workers is not None and scheduler is not None:
        raise click.BadParameter("give --workers (a local cluster) or --scheduler (an existing one), not both",
                                 param_hint="--workers")
    if (workers is not None or scheduler is not None) and with_rows:
        raise click.BadParameter("--workers/--scheduler build the default and vineyard-only maps; the row stage "
                                 "(--rows) runs in one process", param_hint="--rows")
    row_opts = None
    if with_rows:
        from .rows import RowOptions

        row_opts = RowOptions(row_width=row_width) if route_radius is None else \
            RowOptions(row_width=row_width, route_radius=route_radius)
    from .io.image import mosaic_inputs, mosaic_vrt

    inputs = mosaic_inputs(tiles)
    mosaic = None
    if len(inputs) > 1 or tiles[0].is_dir():
        import os

        for t in tiles:  # vinemap's own pictures carry world files: they would be read as tiles next time
            if t.is_dir() and os.path.realpath(t) == os.path.realpath(out_dir):
                raise click.BadParameter(f"{t} is both a folder of tiles and the output folder; write the map "
                                         f"elsewhere (-o)", param_hint="-o")
        mosaic = mosaic_vrt(inputs)
        if name is None:
            name = tiles[0].resolve().name if len(tiles) == 1 else f"{_tile_name(inputs[0])}_mosaic"
    tile = inputs[0]
    name = _output_name(name, tile)
    model, fusion = _map_models(model_path, vineyard_only)
    if fusion is not None and (occupied_thresh, free_thresh, min_confidence) != (0.65, 0.196, 0.5):
        import logging

        logging.getLogger("vinemap").warning(
            "--occupied-thresh/--free-thresh/--min-confidence shape the vineyard map (--vineyard-only, --model) "
            "and the row stage's vineyard; the default traversability map uses its stage's threshold (%g)",
            fusion.threshold)
    if mosaic is not None and reproject is not None:
        raise click.BadParameter("--reproject warps one raster; reproject the tiles first, or build their VRT",
                                 param_hint="--reproject")
    if reproject is not None and reproject.lower() == "utm":
        from .io.crs import utm_for

        probe = open_raster(tile, reproject=None)
        try:
            if not hasattr(probe, "close"):
                raise click.BadParameter(f"{tile}: --reproject reads GeoTIFF or VRT rasters", param_hint="--reproject")
            reproject = utm_for(probe.crs, probe.transform, probe.width, probe.height) if probe.crs else None
        finally:
            if hasattr(probe, "close"):
                probe.close()
        if reproject is None:
            raise click.BadParameter(f"{tile}: no UTM zone for its centre (no CRS, or outside 80 S - 84 N)",
                                     param_hint="--reproject")
    if mosaic is not None:
        from .io.image import MosaicRaster

        source = MosaicRaster(inputs, name)
    else:
        source = open_raster(tile, reproject=reproject)
    try:
        check_map_options(source, model, opts, row_opts)
        out_dir = check_writable_dir(out_dir, create=False)
        # the YAML is the map (its other files carry generation tags): refuse before segmenting
        _refuse_existing([out_dir / f"{name}.yaml"], overwrite)
        if workers is not None or scheduler is not None:
            from .pipeline import _resamples

            gsd = resolution if resolution is not None else source.gsd
            if _resamples(gsd, model):
                raise UsageError(f"--workers/--scheduler: {tile} ({gsd:g} m/px) is resampled to the model's "
                                 f"{model.gsd:g} m/px, which runs in one process; drop --workers/--scheduler")
        if workers is not None and row_opts is None:
            import logging

            from ._jit import NOTE
            from .pipeline import map_block_plan

            if len(map_block_plan((source.height, source.width), model, fusion, block_size)) == 1:
                # a local cluster would only add its start-up (2-3x the build of such a raster)
                logging.getLogger("vinemap").log(
                    NOTE, "--workers %d: %s (%dx%d px) fits one block of --block-size %d px; built in this "
                    "process instead (no local cluster)", workers, tile.name if mosaic is None else name,
                    source.width, source.height, block_size or _default_block_size())
                workers = None
        with _use_jobs(jobs), _client(scheduler, workers) as client, \
                progress_bar(f"segmenting {tile.name}") as progress:
            if client is not None and jobs is None and workers is not None:
                from .blocks import local_jobs

                jobs = local_jobs(workers)
            built = build_map(source, model, opts, gsd=resolution, n_jobs=jobs, progress=progress, rows=row_opts,
                              name=name, traversability=fusion, block_size=block_size, client=client)
    finally:
        if hasattr(source, "close"):
            source.close()
    with _use_jobs(jobs):
        written = write_build_outputs(out_dir, name, built, overwrite=overwrite, n_jobs=jobs, mosaic=mosaic)
    for p in written:
        if not p.name.endswith((".pgw", ".wld", ".prj", ".aux.xml")):  # the sidecars go unsaid
            echo_path(p)


def _default_block_size() -> int:
    from .blocks import BLOCK_SIZE

    return BLOCK_SIZE


COMMANDS = [train, segment, evaluate, build]
