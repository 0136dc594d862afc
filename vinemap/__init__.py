"""vinemap: vineyard segmentation from aerial imagery into robot-ready maps.

The pipeline, as functions (see the README for the command line)::

    tile = vinemap.read_tile("tile.png")                  # RGB + georeference
    model = vinemap.load_model()                           # shipped 2-class model
    tile = vinemap.photometric.normalised_source(tile, model)   # onto the training tiles' light
    seg = vinemap.segment_image(tile.image, model)         # per-pixel probabilities
    grid = vinemap.occupancy_from_probability(seg.vineyard)
    x0, y0 = tile.transform[2], tile.transform[5] + tile.transform[4] * grid.shape[0]   # lower-left corner
    yaml_path, pgm = vinemap.write_map(grid, vinemap.MapMetadata("tile.pgm", 0.25, (x0, y0, 0.0)), "maps/tile")
    m = vinemap.read_map(yaml_path)                        # any map_server map
    result = vinemap.plan.plan(m.grid, (x0 + 10, y0 + 10), (x0 + 190, y0 + 10),
                               resolution=m.metadata.resolution, origin=m.metadata.origin)
    rows = vinemap.detect_rows(tile.image, grid == 100, grid, resolution=0.25)   # the row stage
    rows.parcels[0].pattern, rows.parcels[0].azimuth_deg, len(rows.corridors)

Submodules are imported on first use, so the command line starts quickly.
"""

from __future__ import annotations

import importlib

from .errors import *  # noqa: F401,F403

__version__ = "0.1.0"

_API = {
    "SVMArrays": "model", "SegmentationModel": "model",
    "VineyardClassifier": "classifier",
    "block_histogram": "descriptors", "lbp_codes": "descriptors", "pixel_bins": "descriptors",
    "score_labels": "evaluate",
    "Tile": "io.image", "read_mask": "io.image", "read_tile": "io.image",
    "MapMetadata": "io.mapfile", "OccupancyMap": "io.mapfile", "read_map": "io.mapfile", "write_map": "io.mapfile",
    "map_files": "io.mapfile",
    "default_model_path": "io.model", "load_model": "io.model", "save_model": "io.model",
    "downsample_occupancy": "occupancy", "occupancy_from_classes": "occupancy",
    "occupancy_from_probability": "occupancy",
    "astar_path": "plan", "check_navigability": "plan", "free_space": "plan", "ompl_path": "plan",
    "validate_path": "plan",
    "Segmentation": "segment", "segment_image": "segment",
    "RowOptions": "rows", "RowResult": "rows", "detect_rows": "rows", "score_rows": "rows",
    "corridor_check": "rows", "read_rows_truth": "rows", "rows_feature_collection": "io.vector",
    "CoveragePlan": "cover", "coverage_plan": "cover",
}

#: submodules reachable as attributes (``vinemap.plan.plan``), imported on first use
_SUBMODULES = ("blocks", "classifier", "cover", "descriptors", "ensemble", "evaluate", "grid", "io", "model",
               "occupancy", "orchards", "photometric", "pipeline", "plan", "planning", "render", "rows", "segment",
               "structures", "testing", "tracks", "training", "traversability")

__all__ = sorted(_API) + ["__version__"]


def __getattr__(name: str):
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'vinemap' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(_API) | set(_SUBMODULES))
