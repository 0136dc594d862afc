"""The jobs behind the CLI: segment a tile file, build its map (paths in, files out)."""

from __future__ import annotations

import logging
import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from .errors import UsageError, VinemapError
from .io.atomic import check_writable_dir
from .io.image import MAX_PIXELS, Tile, encode_png
from .io.mapfile import MapMetadata, encode_pgm, map_yaml_text
from .model import SegmentationModel
from .occupancy import (FREE, OCCUPIED, UNKNOWN, downsample_occupancy, occupancy_from_classes,
                        occupancy_from_probability, remove_specks)
from .render import HEAT_PALETTE, class_map_image, class_palette, heatmap, heatmap_index, occupancy_gray, overlay
from .segment import Segmentation, StripResult, default_jobs, segment_image, segment_strips

__all__ = ["segment_tile", "segmentation_pictures", "segmentation_pngs", "encode_pngs", "MapOptions", "BuiltMap",
           "build_map", "check_map_options", "write_build_outputs", "MAP_CLASSES", "map_class_index", "map_block_plan"]

log = logging.getLogger("vinemap")


def _resize(a: np.ndarray, shape: tuple[int, int], interpolation) -> np.ndarray:
    return cv2.resize(a, (shape[1], shape[0]), interpolation=interpolation)


def segment_tile(tile: Tile, model: SegmentationModel, *, gsd: float | None = None, n_jobs: int | None = None,
                 progress=None, extra=None, normalise: bool = True):
    """Segment a tile, resampling it to the model's GSD when its own is known and differs.

    With ``normalise`` (the default) the tile is first normalised as the model
    reads rasters (:func:`vinemap.photometric.normalised_source`); pass False
    for a tile that already is.

    ``gsd`` (m/px) overrides the tile's georeference.  Probabilities are
    returned at the tile's own size.  With ``extra``, a function
    ``extra(image, valid, segmentation) -> (h, w) float32`` called at the
    model's GSD, returns ``(segmentation, extra map at the tile's size)``.
    """
    if normalise:
        from .photometric import normalised_source

        tile = normalised_source(tile, model)
    gsd = gsd if gsd is not None else tile.gsd
    image, valid = tile.image, tile.valid
    H, W = image.shape[:2]
    scale = 1.0 if gsd is None else gsd / model.gsd
    if abs(scale - 1.0) > 0.01:
        shape = (max(1, round(H * scale)), max(1, round(W * scale)))
        if shape[0] * shape[1] > MAX_PIXELS:
            raise VinemapError(f"{tile.path}: resampling from {gsd:g} to the model's {model.gsd:g} m/px would give "
                               f"{shape[1]}x{shape[0]} px, over the limit of {MAX_PIXELS} pixels; check --resolution")
        log.info("resampling %s from %.4g to %.4g m/px (%dx%d -> %dx%d px)", tile.path, gsd, model.gsd,
                 W, H, shape[1], shape[0])
        interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR
        small = _resize(image, shape, interp)
        small_valid = _resize(valid.astype(np.uint8), shape, cv2.INTER_NEAREST).astype(bool)
        _check_window(tile, small.shape, model)
        seg = segment_image(small, model, valid=small_valid, n_jobs=n_jobs, progress=progress)
        maps = list(seg.probabilities)
        if extra is not None:
            maps.append(extra(small, small_valid, seg))
        # resize p * valid and valid, then divide: no-data does not pull neighbours towards 0
        weight = _resize(small_valid.astype(np.float32), (H, W), cv2.INTER_LINEAR)
        prob = np.stack([_resize(np.where(small_valid, p, 0).astype(np.float32), (H, W), cv2.INTER_LINEAR)
                         for p in maps])
        with np.errstate(invalid="ignore", divide="ignore"):
            prob /= weight
        prob[:, ~valid | (weight <= 0)] = np.nan
        out = Segmentation(prob[: len(seg.probabilities)].astype(np.float32), seg.classes, valid)
        return (out, prob[-1].astype(np.float32)) if extra is not None else out
    _check_window(tile, image.shape, model)
    seg = segment_image(image, model, valid=valid, n_jobs=n_jobs, progress=progress)
    return (seg, extra(image, valid, seg)) if extra is not None else seg


def _resamples(gsd: float | None, model: SegmentationModel) -> bool:
    """Whether a raster of this GSD is resampled to the model's (and so segmented whole, in one process)."""
    return gsd is not None and abs(gsd / model.gsd - 1.0) > 0.01


def _check_window(tile, shape, model: SegmentationModel) -> None:
    w = min(model.windows)
    if shape[0] < w or shape[1] < w:
        raise VinemapError(
            f"{tile.path}: tile of {shape[1]}x{shape[0]} px (at the model's {model.gsd} m/px) is smaller "
            f"than the {w}x{w} px descriptor window"
        )


def encode_pngs(pictures: dict[str, np.ndarray], n_jobs: int | None = None,
                palettes: dict | None = None) -> dict[str, bytes]:
    """PNG-encode several pictures on threads (OpenCV releases the GIL); default: one per CPU.

    A picture whose key is in ``palettes`` is an (M, N) index into that
    palette and becomes a palette PNG; other (M, N) pictures are grey, and
    (M, N, 3) ones RGB (:func:`vinemap.io.image.encode_png`).  The largest go
    first, so the threads finish together.
    """
    palettes = palettes or {}
    n = default_jobs() if n_jobs is None else int(n_jobs)
    order = sorted(pictures, key=lambda k: -np.asarray(pictures[k]).size)
    with ThreadPoolExecutor(max(1, min(n, len(pictures)))) as ex:
        futures = {k: ex.submit(encode_png, pictures[k], palette=palettes.get(k)) for k in order}
        return {k: futures[k].result() for k in pictures}


def segmentation_pictures(tile: Tile, seg: Segmentation) -> dict[str, np.ndarray]:
    """RGB pictures: the vineyard heatmap, the class map and the class map over the tile."""
    classes = class_map_image(seg.labels, seg.classes)
    return {
        "vineyard": heatmap(seg.vineyard),
        "classes": classes,
        "overlay": overlay(tile.image, classes),
    }


def segmentation_pngs(tile: Tile, seg: Segmentation, n_jobs: int | None = None) -> dict[str, bytes]:
    """PNG bytes of ``vinemap segment``'s pictures, pixel for pixel on the tile: the vineyard heatmap and the
    class map as palette PNGs (:data:`vinemap.render.HEAT_PALETTE`, :func:`vinemap.render.class_palette`), the
    class map over the tile as RGB."""
    labels = seg.labels
    palette = class_palette(seg.classes)
    pictures = {"vineyard": heatmap_index(seg.vineyard), "classes": labels,
                "overlay": overlay(tile.image, palette[labels])}
    return encode_pngs(pictures, n_jobs=n_jobs, palettes={"vineyard": HEAT_PALETTE, "classes": palette})


@dataclass(frozen=True)
class MapOptions:
    """How a segmentation becomes an occupancy grid (see ``vinemap build --help``)."""

    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    min_area: float = 1.0  # m^2; specks smaller than this are removed
    resolution: float | None = None  # m/px override
    origin: tuple[float, float] | None = None
    map_resolution: float | None = None
    local_frame: bool = False  # map origin (0, 0); the corner's CRS coordinates kept as `datum`
    crs: str | None = None  # --crs: the CRS of --origin (or of a bare image's coordinates)
    gis: bool = False  # --gis: GeoTIFFs of the probabilities, classes and grid, and parcel polygons
    sheet_size: int = 16384  # cells: a larger map is written as sheets of at most this many cells a side
    occupied_classes: tuple[str, ...] = ("vineyard", "trees")
    free_classes: tuple[str, ...] = ("road", "other")
    min_confidence: float = 0.5


def _georeference(source, opts: MapOptions, model: SegmentationModel, *, warn: bool = False):
    """(resolution, origin_xy, crs, transform) of the raster's lower-left corner.

    The file's transform (GeoTIFF or world file) gives both; ``--resolution``
    overrides the pixel size and ``--origin`` the lower-left corner, each on its
    own (with only ``--resolution``, the file's upper-left corner is kept).
    """
    H = source.height
    file_res, top_left = None, None
    if source.transform is not None:
        a, b, c, d, e, f = source.transform
        if b != 0 or d != 0:
            raise VinemapError(f"{source.path}: rotated rasters are not supported (map_server maps are north-up)")
        if not math.isclose(abs(a), abs(e), rel_tol=1e-6):
            raise VinemapError(f"{source.path}: pixels are not square ({a} x {e}); resample the raster first")
        if e > 0:
            raise VinemapError(f"{source.path}: south-up raster (positive row spacing) is not supported")
        if a < 0:
            raise VinemapError(f"{source.path}: east-to-west raster (negative column spacing) is not supported")
        file_res, top_left = a, (c, f)
    if warn and source.transform is None and opts.resolution is None and opts.origin is None:
        log.warning("%s has no georeference (no GeoTIFF transform or world file): assuming the model's %.4g m/px "
                    "and origin (0, 0); pass --resolution and --origin to set them", source.path, model.gsd)
    res = opts.resolution if opts.resolution is not None else (file_res or model.gsd)
    if opts.origin is not None:
        ox, oy = opts.origin
    elif top_left is not None:
        ox, oy = top_left[0], top_left[1] - H * res
    else:
        ox, oy = 0.0, 0.0
    transform = (res, 0.0, ox, 0.0, -res, oy + H * res)
    crs = source.crs
    if opts.crs is not None:
        if source.crs and opts.origin is None:
            raise UsageError(f"--crs {opts.crs}: {source.path} has its own CRS ({source.crs}); --crs names the CRS "
                             f"of --origin (or of a bare image's), and --reproject warps a raster to another CRS")
        crs = opts.crs
    elif opts.origin is not None and source.crs:
        # the numbers of --origin are the user's: the YAML must not claim they are in the raster's CRS
        if warn:
            log.warning("--origin without --crs: the map names no CRS (pass --crs %s if --origin is in the "
                        "raster's CRS)", source.crs)
        crs = None
    if crs:
        from .io.crs import check_crs

        check_crs(crs, source.path, transform=source.transform or transform, width=source.width, height=H)
    return float(res), (float(ox), float(oy)), crs, transform


def _map_factor(opts: MapOptions, res: float) -> int:
    """Whole factor from the tile's resolution to ``--map-resolution`` (1 when not given)."""
    if opts.map_resolution is None or math.isclose(opts.map_resolution, res, rel_tol=1e-9):
        return 1
    factor = opts.map_resolution / res
    if factor < 1 or not math.isclose(factor, round(factor), rel_tol=0, abs_tol=1e-6):
        raise UsageError(f"--map-resolution == {opts.map_resolution}, must be a whole multiple of the "
                         f"image resolution {res} m/px")
    return int(round(factor))


#: most sheets a map is written as (each a map_server map of about five files; `vinemap info` reads an
#: index of this many within its YAML limits)
MAX_SHEETS = 256


def check_map_options(source, model: SegmentationModel, opts: MapOptions, rows=None) -> None:
    """Everything about the options that can fail, checked before any segmentation."""
    res, _, _, _ = _georeference(source, opts, model)
    scale = res / model.gsd  # as segment_tile resamples it: a tile under the window is that, not a --min-area
    shape = ((max(1, round(source.height * scale)), max(1, round(source.width * scale)))
             if abs(scale - 1.0) > 0.01 else (source.height, source.width))
    _check_window(source, shape, model)
    tile_m2 = source.height * source.width * res * res
    if opts.min_area > tile_m2:
        raise UsageError(f"--min-area == {opts.min_area:g} m², larger than the whole tile ({tile_m2:g} m²): every "
                         f"obstacle would be removed")
    if rows is not None and rows.min_spacing / res < 3:
        raise UsageError(f"--rows: vine rows {rows.min_spacing:g} m apart are not resolvable at {res:g} m/px "
                         f"(the row stage needs 3 px between rows); check --resolution")
    factor = _map_factor(opts, res)  # a --map-resolution that is no whole multiple fails here
    if not 1 <= opts.sheet_size <= 32767:
        shown = str(opts.sheet_size) if len(str(opts.sheet_size)) <= 20 else f"{str(opts.sheet_size)[:12]}..."
        raise UsageError(f"--sheet-size == {shown}, must be 1..32767 cells (nav2's limit)")
    h, w = -(-source.height // factor), -(-source.width // factor)  # the map's cells
    n = int(opts.sheet_size)
    if max(h, w) > n and -(-h // n) * -(-w // n) > MAX_SHEETS:
        least = n
        while -(-h // least) * -(-w // least) > MAX_SHEETS:
            least = max(least + 1, int(least * 1.05))
        while least > n + 1 and -(-h // (least - 1)) * -(-w // (least - 1)) <= MAX_SHEETS:
            least -= 1
        raise UsageError(f"--sheet-size == {n} would cut the {w} x {h} cell map into "
                         f"{-(-h // n) * -(-w // n)} sheets, more than {MAX_SHEETS}; give --sheet-size "
                         f"{least} or more")
    if len(model.classes) > 2:
        unknown = sorted(set(opts.occupied_classes + opts.free_classes) - set(model.classes))
        if unknown:
            raise UsageError(f"--occupied-classes/--free-classes name unknown classes {unknown}; the model's "
                             f"classes are {list(model.classes)}")
    elif opts.occupied_classes != MapOptions.occupied_classes or opts.free_classes != MapOptions.free_classes:
        log.warning("--occupied-classes/--free-classes apply to 4-class models; this 2-class model maps its "
                    "vineyard probability with --occupied-thresh/--free-thresh")


def _vineyard(seg: Segmentation, opts: MapOptions, labels: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    """Pixels the model calls vineyard, with the map's own thresholds (where the row stage looks)."""
    if len(seg.classes) == 2:
        return np.nan_to_num(seg.vineyard, nan=0.0) >= opts.occupied_thresh
    return (labels == seg.classes.index("vineyard")) & (confidence >= opts.min_confidence)


def _occupancy(seg: Segmentation, opts: MapOptions, labels: np.ndarray, confidence: np.ndarray) -> np.ndarray:
    if len(seg.classes) == 2:
        return occupancy_from_probability(seg.vineyard, occupied_thresh=opts.occupied_thresh,
                                          free_thresh=opts.free_thresh, valid=seg.valid)
    return occupancy_from_classes(labels, confidence, classes=seg.classes,
                                  occupied_classes=opts.occupied_classes, free_classes=opts.free_classes,
                                  min_confidence=opts.min_confidence, valid=seg.valid)


def _whole(strips: list[StripResult], H: int) -> StripResult:
    """The strips of a raster joined into one."""
    if len(strips) == 1:
        return strips[0]
    raw = None if strips[0].unsmoothed is None else np.concatenate([s.unsmoothed for s in strips], axis=1)
    return StripResult((0, H), np.concatenate([s.image for s in strips]), np.concatenate([s.valid for s in strips]),
                       np.concatenate([s.probabilities for s in strips], axis=1), raw)


#: pictures of rasters larger than this (pixels on a side) are subsampled to fit: they are previews, and
#: a 400 MP raster's pictures then take 0.1 GB, not 0.5 (``--gis`` writes full-resolution GeoTIFFs)
PREVIEW_MAX = 4096
#: ``build``'s overlay picture (the class map over the tile, RGB) samples every OVERLAY_STEP-th pixel of the
#: other pictures' grid: a photograph compresses badly, and at full resolution it alone took 0.04 s/MP to encode
OVERLAY_STEP = 2


@dataclass(frozen=True)
class BuiltMap:
    """What ``vinemap build`` writes: the grid, its metadata and RGB pictures."""

    grid: np.ndarray
    metadata: MapMetadata
    pictures: dict
    rows: object = None  # a vinemap.rows.RowResult with build --rows
    geojson: dict | None = None
    steps: dict = field(default_factory=dict)  # picture key -> the pixel step it was drawn at
    rasters: dict = field(default_factory=dict)  # --gis: uint8 rasters on the tile's grid (+ "grid")
    parcels: dict | None = None  # --gis: the parcel polygons (GeoJSON FeatureCollection)
    class_names: tuple = ()  # the class picture's and raster's classes: MAP_CLASSES, or the model's
    sheet_size: int = 16384  # a map larger than this (cells, either side) is written as sheets
    #: picture key -> its (256, 3) palette: those pictures are (M, N) indices (``vinemap.render.picture_rgb``);
    #: other (M, N) pictures are grey (the occupancy picture), (M, N, 3) ones RGB
    palettes: dict = field(default_factory=dict)
    route: dict | None = None  # build --rows: the route graph (vinemap.routes.route_feature_collection)


def build_map(source, model: SegmentationModel, opts: MapOptions, *, gsd: float | None = None,
              n_jobs: int | None = None, progress=None, strip_rows: int = 2048, rows=None,
              name: str = "map", traversability=None, block_size: int | None = None, client=None) -> BuiltMap:
    """Segment a raster block by block and turn it into an occupancy grid and pictures.

    ``source`` is a :class:`~vinemap.io.image.Tile`, an open
    :class:`~vinemap.io.image.GeoTiffRaster` or a
    :class:`~vinemap.io.image.MosaicRaster`.  A raster larger than
    ``block_size`` pixels (default :data:`vinemap.blocks.BLOCK_SIZE`) is
    processed in blocks with halos (:mod:`vinemap.blocks`): only one block's
    window is in memory at a time, besides the grid (1 byte per pixel), the
    pictures (subsampled to at most ``PREVIEW_MAX`` pixels on a side; the
    overlay to every ``OVERLAY_STEP``-th pixel of that) and,
    with ``opts.gis``, the GIS rasters (1 byte per pixel each).  With a
    dask.distributed ``client`` the blocks are tasks on its workers, with the
    same bytes as a run in this process.

    With ``traversability`` (a :class:`~vinemap.traversability.TraversabilityModel`
    trained on ``model``'s vineyard probability) the map is the traversability map:
    cells whose fused obstacle probability reaches the stage's threshold are
    occupied, the others free.

    With ``rows`` (a :class:`~vinemap.rows.RowOptions`) the row stage
    refines the vineyard into vine rows (occupied) and corridors (free), and
    the result carries the rows and their GeoJSON; the raster is then held in
    memory whole (read in strips), as is a raster whose resolution differs
    from the model's (resampled in memory); neither runs on dask.

    Returns
    -------
    BuiltMap
        ``grid`` (H, W) int8 in image order, ``metadata`` and ``pictures``.
    """
    check_map_options(source, model, opts, rows)
    res, (ox, oy), crs, transform = _georeference(source, opts, model, warn=True)
    H, W = source.height, source.width
    f = max(1, math.ceil(max(H, W) / PREVIEW_MAX))
    own_gsd = gsd if gsd is not None else source.gsd
    if traversability is not None:
        from .traversability import svm_fingerprint

        if svm_fingerprint(model) != traversability.svm_sha256:
            raise VinemapError("the traversability stage was trained on another SVM model: use it with the "
                               "model it names, or build a vineyard-only map (--vineyard-only)")
    resample = _resamples(own_gsd, model)
    from .photometric import normalised_source

    source = normalised_source(source, model)  # every stage below reads the normalised raster
    if rows is None and not resample:
        from .blocks import BLOCK_SIZE

        grid, pics, rasters, any_valid = _build_blocks(source, model, traversability, opts, f,
                                                       BLOCK_SIZE if block_size is None else int(block_size),
                                                       n_jobs=n_jobs, progress=progress, client=client)
        vine = vine_grid = None
    else:
        if client is not None:
            raise UsageError("--workers/--scheduler build the default and vineyard-only maps; the row stage "
                             "(--rows) and rasters resampled to the model's resolution run in one process")
        grid, pics, rasters, any_valid, vine, vine_grid = _build_whole(
            source, model, traversability, opts, f, own_gsd, resample, rows, n_jobs=n_jobs, progress=progress,
            strip_rows=strip_rows)
    if not any_valid:
        raise VinemapError(f"{source.path}: no valid pixels (all no-data or fully transparent)")
    min_cells = int(math.ceil(opts.min_area / (res * res))) if opts.min_area > 0 else 0
    grid = remove_specks(grid, min_cells, out=grid)
    if vine_grid is not None:
        vine_grid = grid if traversability is None else remove_specks(vine_grid, min_cells)
    if log.isEnabledFor(logging.INFO):
        occ = unk = 0
        for r in range(0, H, 4096):  # in strips: no grid-sized mask
            occ += np.count_nonzero(grid[r:r + 4096] > 0)
            unk += np.count_nonzero(grid[r:r + 4096] < 0)
        log.info("%s: segmented %dx%d px; %.1f%% of the cells occupied, %.1f%% unknown", source.path, W, H,
                 100.0 * occ / grid.size, 100.0 * unk / grid.size)
    row_result = None
    if rows is not None:
        from .rows import detect_rows

        image, valid = (source.image, source.valid) if isinstance(source, Tile) else source.read_rows(0, H)
        row_result = detect_rows(image, vine & (vine_grid > 0), vine_grid, resolution=res, options=rows,
                                 n_jobs=n_jobs, valid=valid)
        if traversability is None:
            grid = row_result.grid
        else:  # the row stage's grid inside its vineyard blocks, the traversability map elsewhere
            grid = np.where(row_result.parcel_labels > 0, row_result.grid, grid)
        pats = [q.pattern for q in row_result.parcels]
        log.info("row stage: %d parcels (%d rows, %d grid, %d unclear), %d row lines, %d corridors",
                 len(pats), pats.count("rows"), pats.count("grid"), pats.count("unclear"), len(row_result.rows),
                 len(row_result.corridors))
        from .render import rows_image

        pics["rows"] = rows_image(image, grid, row_result, step=f)
        del image, valid
    classes = tuple(model.classes)
    if traversability is not None:  # the pictures and the GIS classes tell what the map says
        vine_index = classes.index("vineyard")
        pics["classes"] = map_class_index(grid[::f, ::f], pics["classes"] == vine_index)
        if "classes" in rasters:
            rasters["classes"] = map_class_index(grid, rasters["classes"] == vine_index)
        classes = MAP_CLASSES
    pics["overlay"] = overlay(pics["overlay"], class_palette(classes)[pics["classes"][::OVERLAY_STEP,
                                                                                       ::OVERLAY_STEP]])
    top = oy + H * res
    factor = _map_factor(opts, res)
    if factor > 1:
        grid = downsample_occupancy(grid, factor)
        res = float(opts.map_resolution)
        oy = top - grid.shape[0] * res  # the top edge stays; a partial bottom row extends the map down
    g = max(1, math.ceil(max(grid.shape) / PREVIEW_MAX))
    pics["occupancy"] = occupancy_gray(grid[::g, ::g])
    extras = {"source_image": str(source.path)}
    if crs:
        extras["crs"] = crs
    extras["transform"] = [float(v) for v in transform]
    origin = (float(ox), float(oy), 0.0)
    if opts.local_frame:
        # a local map frame (robot_localization's navsat_transform style): the map's lower-left corner is
        # (0, 0) and its CRS coordinates are the recorded datum; map frame = CRS - datum
        extras["datum"] = {"x": float(ox), "y": float(oy), "crs": crs}
        origin = (0.0, 0.0, 0.0)
    meta = MapMetadata(image="map.pgm", resolution=float(res), origin=origin,
                       occupied_thresh=0.65, free_thresh=0.196, extras=extras)
    geojson = None
    if row_result is not None:
        from .io.vector import rows_feature_collection

        # with --origin the coordinates are in the map frame given, not in the raster's CRS
        geojson = rows_feature_collection(row_result, transform=transform, crs=crs,
                                          resolution=transform[0], name=f"{name}_rows")
    steps = {k: f for k in pics}
    steps["overlay"] = f * OVERLAY_STEP
    steps["occupancy"] = g
    palettes = {k: HEAT_PALETTE for k in ("vineyard", "obstacles") if k in pics}
    palettes["classes"] = class_palette(classes)
    parcels = None
    if rasters:
        from .io.gis import parcels_feature_collection

        vine_p = np.where(rasters["vineyard"] == 255, np.nan, rasters["vineyard"] / np.float32(100))
        parcels = parcels_feature_collection(rasters["classes"], vine_p, classes, transform=transform, crs=crs,
                                             resolution=transform[0], name=f"{name}_parcels",
                                             kinds=("vineyard", "obstacle") if traversability is not None
                                             else ("vineyard", "trees"))
        if geojson is not None:  # the row stage's parcels, rows and corridors in the same file, told apart
            for feat in parcels["features"]:
                feat["properties"]["layer"] = "parcels"
            parcels["features"] += [dict(feat, properties=dict(feat["properties"], layer="rows"))
                                    for feat in geojson["features"]]
        rasters["grid"] = grid
    route = None
    if geojson is not None:
        route = _route(grid, geojson, meta, rows, name)
    return BuiltMap(grid, meta, pics, row_result, geojson, steps, rasters, parcels, classes,
                    int(opts.sheet_size), palettes, route)


def _route(grid, geojson: dict, meta: MapMetadata, rows, name: str) -> dict:
    """The route graph of a row map (:mod:`vinemap.routes`), on the grid it ships with, in a frame whose
    coordinates nav2's float32 keeps to the millimetre: the map frame of a ``--local-frame`` map, else
    ``vinemap_route`` (the map frame with the map's lower-left corner at 0, 0)."""
    from .routes import ROUTE_FRAME, route_feature_collection, route_graph

    datum = meta.extras.get("datum")
    shift = (float(datum["x"]), float(datum["y"])) if datum else (0.0, 0.0)  # row file: CRS; map frame: - datum
    corridors = [{"parcel": f["properties"].get("parcel"), "index": f["properties"].get("index"),
                  "xy": np.asarray(f["geometry"]["coordinates"], float) - shift}
                 for f in geojson["features"] if f["properties"].get("kind") == "corridor"]
    graph = route_graph(grid, corridors, resolution=meta.resolution, origin=meta.origin,
                        robot_radius=rows.route_radius)
    log.info("route graph: %d nodes, %d edges, %d piece(s) %s; %d corridor(s) left out", len(graph.nodes),
             len(graph.edges), len(graph.components), list(graph.components), len(graph.skipped))
    if datum:
        return route_feature_collection(graph, frame="map", name=f"{name}_route")
    return route_feature_collection(graph, frame=ROUTE_FRAME, offset=meta.origin[:2], name=f"{name}_route")


#: the classes of a traversability map's class picture, GIS class raster and parcels: what the map says
#: (free; occupied where the SVM sees vineyard; occupied elsewhere: trees, buildings and other obstacles)
MAP_CLASSES = ("free", "vineyard", "obstacle")


def map_class_index(grid: np.ndarray, vineyard: np.ndarray) -> np.ndarray:
    """Indices into :data:`MAP_CLASSES` of a grid's cells (255 unknown), ``vineyard`` the SVM's vineyard cells.

    Examples
    --------
    >>> map_class_index(np.array([[0, 100, 100, -1]], np.int8), np.array([[True, True, False, True]]))
    array([[  0,   1,   2, 255]], dtype=uint8)
    """
    grid = np.asarray(grid)
    out = np.where(grid == OCCUPIED, np.where(vineyard, 1, 2), np.where(grid == FREE, 0, 255))
    return out.astype(np.uint8)


def map_block_plan(shape: tuple[int, int], model: SegmentationModel, traversability=None,
                   block_size: int | None = None) -> list:
    """The blocks (:func:`vinemap.blocks.plan_blocks`) that :func:`build_map` cuts a raster of ``shape`` into."""
    from .blocks import BLOCK_ALIGN, BLOCK_SIZE, block_align, block_halo, plan_blocks

    return plan_blocks(tuple(shape), BLOCK_SIZE if block_size is None else int(block_size),
                       block_halo(model, traversability),
                       align=math.lcm(BLOCK_ALIGN, block_align(model, traversability)))


def _build_blocks(source, model, traversability, opts, f, block_size, *, n_jobs, progress, client):
    """The grid, pictures and GIS rasters of a raster built block by block (:mod:`vinemap.blocks`)."""
    from .blocks import block_halo, map_blocks

    H, W = source.height, source.width
    _check_window(source, (H, W), model)
    blocks = map_block_plan((H, W), model, traversability, block_size)
    if len(blocks) > 1:
        log.info("%s: %d blocks of %d px (halo %d px)%s", source.path, len(blocks), block_size,
                 block_halo(model, traversability), " on dask" if client is not None else "")
    grid = np.empty((H, W), np.int8)
    keys = ("vineyard", "classes", "overlay") + (("obstacles",) if traversability is not None else ())
    pics, pstep = _picture_arrays(keys, H, W, f)
    rasters = {}
    if opts.gis:
        rasters = {k: np.full((H, W), 255, np.uint8) for k in ("vineyard", "classes")}
        if traversability is not None:
            rasters["obstacles"] = np.full((H, W), 255, np.uint8)
    any_valid = False
    for res in map_blocks(source, model, traversability, opts, blocks, f, n_jobs=n_jobs, progress=progress,
                          client=client):
        (a, b), (c, d) = blocks[res.index].rows, blocks[res.index].cols
        grid[a:b, c:d] = res.grid
        for k, p in res.pictures.items():
            g = pstep[k]
            pics[k][-(-a // g):-(-b // g), -(-c // g):-(-d // g)] = p
        for k, r in res.rasters.items():
            rasters[k][a:b, c:d] = r
        any_valid = any_valid or res.any_valid
    return grid, pics, rasters, any_valid


def _picture_arrays(keys, H: int, W: int, f: int):
    """Empty pictures of an H x W raster, by key, and the pixel step of each: every ``f``-th pixel, the overlay
    (RGB) every ``f * OVERLAY_STEP``-th; the others are (M, N) palette indices."""
    steps = {k: f * OVERLAY_STEP if k == "overlay" else f for k in keys}
    pics = {k: np.empty((-(-H // g), -(-W // g)) + ((3,) if k == "overlay" else ()), np.uint8)
            for k, g in steps.items()}
    return pics, steps


def _build_whole(source, model, traversability, opts, f, own_gsd, resample, rows, *, n_jobs, progress,
                 strip_rows):
    """The grid, pictures and rasters of a raster held whole (the row stage, or resampling to the model's
    GSD), with the row stage's vineyard mask and grid."""
    if traversability is not None:
        from .traversability import obstacle_probability

    H, W = source.height, source.width
    pobs_full = None
    if resample:
        tile = source if isinstance(source, Tile) else Tile(*source.read_rows(0, H), source.transform,
                                                             source.crs, source.path)
        if traversability is None:
            seg = segment_tile(tile, model, gsd=own_gsd, n_jobs=n_jobs, progress=progress, normalise=False)
        else:  # the stage reads the unsmoothed probabilities (at the model's GSD); the row stage, the model's
            seg, pobs_full = segment_tile(
                tile, replace(model, smooth_sigma=0.0), gsd=own_gsd, n_jobs=n_jobs, progress=progress,
                extra=lambda im, va, sg: obstacle_probability(im, sg.vineyard, traversability,
                                                              resolution=model.gsd, valid=va), normalise=False)
            if rows is not None:
                seg = segment_tile(tile, model, gsd=own_gsd, n_jobs=n_jobs, normalise=False)
        strips = [StripResult((0, H), tile.image, seg.valid, seg.probabilities)]
    else:
        _check_window(source, (H, W), model)
        # the fusion stage reads unsmoothed probabilities; the smoothed ones serve only the row stage
        only_raw = traversability is not None and rows is None
        strips = segment_strips(source.read_rows, (H, W), replace(model, smooth_sigma=0.0) if only_raw else model,
                                n_jobs=n_jobs, strip_rows=f * math.ceil(strip_rows / f), progress=progress,
                                unsmoothed=traversability is not None and not only_raw)
    if traversability is not None:
        strips = [_whole(list(strips), H)]
    grid = np.empty((H, W), np.int8)
    # the row stage refines the vineyard map (the model's own), whichever map is written
    vine = np.zeros((H, W), bool) if rows is not None else None
    vine_grid = (grid if traversability is None else np.empty((H, W), np.int8)) if rows is not None else None
    pics, pstep = _picture_arrays(("vineyard", "classes", "overlay"), H, W, f)
    go = pstep["overlay"]
    rasters = {k: np.full((H, W), 255, np.uint8) for k in ("vineyard", "classes")} if opts.gis else {}
    if opts.gis and traversability is not None:
        rasters["obstacles"] = np.full((H, W), 255, np.uint8)
    any_valid = False
    for st in strips:
        a, b = st.rows
        any_valid = any_valid or bool(st.valid.any())
        seg = Segmentation(st.probabilities, model.classes, st.valid)
        labels, confidence = seg.labels_and_confidence()
        if traversability is None or vine_grid is not None:
            occ = _occupancy(seg, opts, labels, confidence)
        if traversability is None:
            grid[a:b] = occ
        else:
            if pobs_full is not None:
                pobs = pobs_full
            else:
                raw = Segmentation(st.probabilities if st.unsmoothed is None else st.unsmoothed, model.classes,
                                   st.valid)
                pobs = obstacle_probability(st.image, raw.vineyard, traversability, resolution=model.gsd,
                                            valid=st.valid)
            grid[a:b] = np.where(pobs >= np.float32(traversability.threshold), OCCUPIED, FREE)
            grid[a:b][~st.valid | np.isnan(pobs)] = UNKNOWN  # NaN: no data to decide from (resampled edges)
            pics["obstacles"] = heatmap_index(pobs[::f, ::f])
            if "obstacles" in rasters:
                ok = ~np.isnan(pobs)
                rasters["obstacles"][a:b][ok] = np.rint(pobs[ok] * 100).astype(np.uint8)
            if vine_grid is not None:
                vine_grid[a:b] = occ
        if vine is not None:
            vine[a:b] = _vineyard(seg, opts, labels, confidence)
        # the picture rows of this strip: raster rows r in [a, b) with r % step == 0
        pics["vineyard"][-(-a // f):-(-b // f)] = heatmap_index(seg.vineyard[(-a) % f::f, ::f])
        pics["classes"][-(-a // f):-(-b // f)] = labels[(-a) % f::f, ::f]
        pics["overlay"][-(-a // go):-(-b // go)] = st.image[(-a) % go::go, ::go]  # blended in build_map
        if rasters:
            pv = seg.vineyard
            ok = st.valid & ~np.isnan(pv)
            rasters["vineyard"][a:b][ok] = np.rint(pv[ok] * 100).astype(np.uint8)
            rasters["classes"][a:b] = np.where(st.valid, labels, 255).astype(np.uint8)
    return grid, pics, rasters, any_valid, vine, vine_grid


#: the files of a build besides the YAML, as (picture key or file kind, suffix), in writing order
BUILD_FILES = (("vineyard", "_vineyard.png"), ("obstacles", "_obstacles.png"), ("classes", "_classes.png"),
               ("overlay", "_overlay.png"), ("occupancy", "_occupancy.png"), ("rows", "_rows.png"),
               ("rows_geojson", "_rows.geojson"), ("route_geojson", "_route.geojson"), ("mosaic", "_mosaic.vrt"),
               ("vineyard_tif", "_vineyard.tif"), ("obstacles_tif", "_obstacles.tif"),
               ("classes_tif", "_classes.tif"), ("occupancy_tif", "_occupancy.tif"),
               ("parcels_geojson", "_parcels.geojson"), ("image", ".pgm"))


def _build_suffixes(data: dict):
    """(key, suffix) of the files in ``data``: BUILD_FILES, then each picture's and the PGM's world file and
    .prj (``NAME.TAG_vineyard.pgw``, ``NAME.TAG.wld``: the names GDAL looks for beside them)."""
    out = [(k, s) for k, s in BUILD_FILES if k in data]
    for k, s in BUILD_FILES:
        stem = s[: s.rindex(".")]
        for side, ext in (("_world", ".pgw" if s.endswith(".png") else ".wld"), ("_prj", ".prj"),
                          ("_aux", s[len(stem):] + ".aux.xml")):
            if k + side in data:
                out.append((k + side, stem + ext))
    return out


def write_build_outputs(out_dir: str | os.PathLike, name: str, built: BuiltMap, *,
                        overwrite: bool = False, n_jobs: int | None = None, mosaic: str | None = None) -> list[Path]:
    """Write the pictures, the PGM and the YAML naming them all (last, the commit point).

    The files besides the YAML carry the generation tag of
    :func:`vinemap.io.atomic.write_map_set` (``NAME.TAG.pgm``,
    ``NAME.TAG_vineyard.png``, ...) and the YAML lists them under ``files:``,
    so the folder holds the whole old map or the whole new one whatever stops
    the run.  ``mosaic`` is the VRT of a build from several tiles: written as
    ``NAME.TAG_mosaic.vrt`` and named as the map's ``source_image``.  With
    ``overwrite``, a sheet map of this name (an index and its sheets) goes
    once the single map is in place, as a single map does once a sheet map's
    index is.
    """
    if max(built.grid.shape) > built.sheet_size:
        return _write_sheets(out_dir, name, built, overwrite=overwrite, n_jobs=n_jobs, mosaic=mosaic)
    out_dir = check_writable_dir(out_dir, create=False)
    if overwrite and (Path(out_dir) / f"{name}_sheets.yaml").is_file():
        # a sheet map rebuilt whole: its index and sheets go once the single map is in place
        written = _write_single_map(out_dir, name, built, overwrite=overwrite, n_jobs=n_jobs, mosaic=mosaic)
        _remove_sheet_index(out_dir, name)
        return written
    return _write_single_map(out_dir, name, built, overwrite=overwrite, n_jobs=n_jobs, mosaic=mosaic)


def _old_sheets(out_dir, name: str) -> list[str] | None:
    """The sheet names (``NAME_rIcJ``) the existing index ``NAME_sheets.yaml`` lists, or None when there is
    none (or it is not vinemap's)."""
    import re

    from .io.atomic import _read_yaml

    doc = _read_yaml(Path(out_dir) / f"{name}_sheets.yaml")
    if not doc or doc.get("vinemap_sheets") != 1 or not isinstance(doc.get("sheets"), list):
        return None
    pattern = re.compile(rf"({re.escape(name)}_r\d+c\d+)\.yaml")
    return [m.group(1) for e in doc["sheets"] if isinstance(e, dict) and isinstance(e.get("yaml"), str)
            and (m := pattern.fullmatch(e["yaml"]))]


def _remove_sheet_index(out_dir, name: str) -> None:
    """Remove the sheet map ``NAME``: its index first, then its sheets."""
    from .io.atomic import folder_lock, remove_map_set

    with folder_lock(Path(os.path.realpath(out_dir))):
        sheets = _old_sheets(out_dir, name)
        if sheets is None:
            return
        remove_map_set(out_dir, f"{name}_sheets")
        for sname in sheets:
            remove_map_set(out_dir, sname)


def _write_single_map(out_dir, name: str, built: "BuiltMap", *, overwrite: bool, n_jobs, mosaic) -> list[Path]:
    from .io.atomic import write_map_set
    from .io.gis import aux_xml, prj_text, world_file

    data = _map_data(built, n_jobs, mosaic)
    meta = built.metadata
    extras = dict(meta.extras)
    crs = extras.get("crs")
    transform = extras["transform"]  # the raster's, in its CRS (not the map frame of --local-frame)
    if built.rasters:
        from .io.gis import cog_bytes
        from .io.vector import encode_geojson
        from .render import CLASS_COLOURS

        r = built.rasters
        data["vineyard_tif"] = cog_bytes(r["vineyard"], transform, crs, description="vineyard probability (%)")
        if "obstacles" in r:
            data["obstacles_tif"] = cog_bytes(r["obstacles"], transform, crs,
                                              description="obstacle probability (%)")
        names = built.class_names
        cmap = {i: (*CLASS_COLOURS[c], 255) for i, c in enumerate(names)}
        data["classes_tif"] = cog_bytes(r["classes"], transform, crs, colormap=cmap, description="class",
                                        tags={f"class_{i}": c for i, c in enumerate(names)})
        grid_t = (meta.resolution, 0.0, transform[2], 0.0, -meta.resolution, transform[5])
        data["occupancy_tif"] = cog_bytes(np.where(r["grid"] < 0, 255, r["grid"]).astype(np.uint8), grid_t, crs,
                                          colormap={0: (255, 255, 255, 255), 100: (0, 0, 0, 255)},
                                          description="occupancy: 0 free, 100 occupied, 255 unknown")
        data["parcels_geojson"] = encode_geojson(built.parcels)
    data["image"] = encode_pgm(built.grid)
    # world files (and the CRS) beside every picture and the PGM, so a GIS places them
    world = _picture_sidecars(data, built, transform, meta.resolution, crs)
    grid_t = (meta.resolution, 0.0, transform[2], 0.0, -meta.resolution, transform[5])
    world["image_world"] = world_file(grid_t)
    if crs:
        world["image_prj"], world["image_aux"] = prj_text(crs), aux_xml(crs)
    data.update(world)
    parts = [(suffix, data[key]) for key, suffix in _build_suffixes(data)]
    kinds = {suffix: key for key, suffix in _build_suffixes(data)}
    extras["source_image"] = os.path.relpath(os.path.abspath(extras["source_image"]), os.path.abspath(out_dir))

    def make_yaml(names: dict[str, str]) -> bytes:
        files = {kinds[suffix]: n for suffix, n in names.items()
                 if suffix != ".pgm" and not kinds[suffix].endswith(("_world", "_prj", "_aux"))}
        ex = dict(extras, files=files)
        if "_mosaic.vrt" in names:
            ex["source_image"] = names["_mosaic.vrt"]
        m = MapMetadata(image=names[".pgm"], resolution=meta.resolution, origin=meta.origin, negate=0,
                        occupied_thresh=meta.occupied_thresh, free_thresh=meta.free_thresh, mode="trinary",
                        extras=ex)
        return map_yaml_text(m).encode()

    # earlier versions wrote these untagged names; overwriting such a map removes them
    legacy = (".pgm", "_vineyard.png", "_obstacles.png", "_classes.png", "_overlay.png", "_occupancy.png",
              "_rows.png", "_rows.geojson")
    return write_map_set(out_dir, name, parts, make_yaml, overwrite=overwrite, legacy=legacy)


def _map_data(built: BuiltMap, n_jobs, mosaic) -> dict:
    """The bytes of a build's pictures, rows GeoJSON and mosaic VRT, by key."""
    from .io.vector import encode_geojson

    data = dict(encode_pngs(built.pictures, n_jobs=n_jobs, palettes=built.palettes))
    if built.geojson is not None:
        data["rows_geojson"] = encode_geojson(built.geojson)
    if built.route is not None:
        data["route_geojson"] = encode_geojson(built.route)
    if mosaic is not None:
        data["mosaic"] = mosaic.encode()
    return data


def _picture_sidecars(data: dict, built: BuiltMap, transform, resolution: float, crs) -> dict:
    """World file, .prj and .aux.xml of every picture in ``data``: the occupancy picture is drawn from the
    (possibly coarser) map grid, the others from the tile."""
    from .io.gis import aux_xml, prj_text, world_file

    grid_t = (resolution, 0.0, transform[2], 0.0, -resolution, transform[5])
    out = {}
    for key in [k for k in data if k in built.steps]:
        out[f"{key}_world"] = world_file(grid_t if key == "occupancy" else transform, built.steps[key])
        if crs:
            out[f"{key}_prj"], out[f"{key}_aux"] = prj_text(crs), aux_xml(crs)
    return out


def _write_sheets(out_dir, name: str, built: BuiltMap, *, overwrite: bool, n_jobs, mosaic) -> list[Path]:
    """A map larger than ``built.sheet_size`` cells: sheets ``NAME_rIcJ`` (each a whole map_server map of at
    most that many cells a side, with its world file), then the index ``NAME_sheets.yaml`` (the sheets, their
    origins and sizes; the pictures and a GeoJSON of the sheets' footprints), written last.  The whole build
    holds the folder's lock; once the index is in place, the sheets of an older layout it does not list go,
    and so does a single map of this name (with ``overwrite``)."""
    from .io.atomic import _missing_folders, _remove_empty_folders, folder_lock, remove_map_set

    out_dir = check_writable_dir(out_dir, create=False)
    made = _missing_folders(out_dir)
    try:
        check_writable_dir(out_dir)
        # one lock for the whole build (every sheet and the index): two builds of one name take turns, so an
        # index never lists another build's sheets
        with folder_lock(Path(os.path.realpath(out_dir))):
            old = _old_sheets(out_dir, name) or []
            written = _write_sheets_locked(out_dir, name, built, overwrite=overwrite, n_jobs=n_jobs, mosaic=mosaic)
            # the index is in place: sheets of the old layout that it does not list, and a single map of this
            # name (overwritten by this sheet map), go
            new = {p.name[:-len(".yaml")] for p in written if p.suffix == ".yaml"}
            for sname in old:
                if sname not in new:
                    remove_map_set(out_dir, sname)
            if overwrite:
                remove_map_set(out_dir, name)
    except BaseException:
        _remove_empty_folders(made)
        raise
    return written


def _write_sheets_locked(out_dir, name: str, built: "BuiltMap", *, overwrite: bool, n_jobs, mosaic) -> list[Path]:
    import yaml

    from .io.atomic import write_map_set
    from .io.gis import aux_xml, prj_text, world_file
    from .io.vector import crs_urn, encode_geojson

    meta = built.metadata
    extras = dict(meta.extras)
    crs = extras.get("crs")
    res = meta.resolution
    ox, oy, _ = meta.origin
    t = extras["transform"]  # the raster's upper-left corner in its CRS
    H, W = built.grid.shape
    n = built.sheet_size
    src = os.path.relpath(os.path.abspath(extras["source_image"]), os.path.abspath(out_dir))
    written, sheets, feats = [], [], []
    for i, r0 in enumerate(range(0, H, n)):
        for j, c0 in enumerate(range(0, W, n)):
            sub = built.grid[r0:r0 + n, c0:c0 + n]
            h, w = sub.shape
            origin = (ox + c0 * res, oy + (H - r0 - h) * res, 0.0)  # the sheet's lower-left, map frame
            x0, y0 = t[2] + c0 * res, t[5] - r0 * res  # its upper-left in the CRS
            st = (res, 0.0, x0, 0.0, -res, y0)
            sname = f"{name}_r{i}c{j}"
            ex = {k: v for k, v in extras.items() if k not in ("source_image", "transform")}
            ex.update(source_image=src, transform=[float(v) for v in st],
                      sheet={"index": f"{name}_sheets.yaml", "row": i, "col": j})
            parts = [(".pgm", encode_pgm(sub)), (".wld", world_file(st))]
            if crs:
                parts += [(".prj", prj_text(crs)), (".pgm.aux.xml", aux_xml(crs))]

            def make_yaml(names, ex=ex, origin=origin):
                return map_yaml_text(MapMetadata(image=names[".pgm"], resolution=res, origin=origin, negate=0,
                                                 occupied_thresh=meta.occupied_thresh,
                                                 free_thresh=meta.free_thresh, mode="trinary",
                                                 extras=ex)).encode()

            written += [p for p in write_map_set(out_dir, sname, parts, make_yaml, overwrite=overwrite)
                        if p.suffix in (".pgm", ".yaml")]
            from .io.atomic import take_interrupt

            if take_interrupt():  # Ctrl-C as this sheet was committed: the index is not, so stop here
                raise KeyboardInterrupt
            del parts
            from .blocks import _trim

            _trim()  # a sheet's PGM bytes are hundreds of MB: give them back before the next
            sheets.append({"yaml": f"{sname}.yaml", "row": i, "col": j, "origin": [float(v) for v in origin],
                           "width": int(w), "height": int(h)})
            ring = [[x0, y0], [x0 + w * res, y0], [x0 + w * res, y0 - h * res], [x0, y0 - h * res], [x0, y0]]
            feats.append({"type": "Feature", "properties": {"sheet": sname, "row": i, "col": j},
                          "geometry": {"type": "Polygon", "coordinates": [ring]}})
    fc = {"type": "FeatureCollection", "name": f"{name}_sheets"}
    urn = crs_urn(crs)
    if urn:
        fc["crs"] = {"type": "name", "properties": {"name": urn}}
    fc["features"] = feats
    data = _map_data(built, n_jobs, mosaic)
    data.update(_picture_sidecars(data, built, t, res, crs))
    parts = [(suffix, data[key]) for key, suffix in _build_suffixes(data)]
    parts.append(("_footprints.geojson", encode_geojson(fc)))
    kinds = {suffix: key for key, suffix in _build_suffixes(data)}
    kinds["_footprints.geojson"] = "footprints"

    def make_index(names):
        doc = {"vinemap_sheets": 1, "resolution": float(res), "origin": [float(v) for v in meta.origin],
               "width": int(W), "height": int(H), "sheet_size": int(n), "crs": crs, "transform": list(t),
               "sheets": sheets, "files": {kinds[sfx]: nm for sfx, nm in names.items()
                                           if not kinds[sfx].endswith(("_world", "_prj", "_aux"))}}
        return yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=1 << 30).encode()

    return written + write_map_set(out_dir, f"{name}_sheets", parts, make_index, overwrite=overwrite)