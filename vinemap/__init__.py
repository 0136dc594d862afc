"""vinemap: vineyard segmentation from aerial imagery into robot-ready maps.

The pipeline, as functions (see the README for the command line)::

    tile = vinemap.read_tile("tile.png")                  # RGB + georeference
    model = vinemap.load_model()                           # shipped 2-class model
    seg = vinemap.segment_image(tile.image, model)         # per-pixel probabilities
    grid = vinemap.occupancy_from_probability(seg.vineyard)
    vinemap.write_map(grid, vinemap.MapMetadata("tile.pgm", 0.25, (x0, y0, 0.0)), "maps/tile")
    m = vinemap.read_map("maps/tile.yaml")                 # any map_server map
    result = vinemap.plan.plan(m.grid, (x0 + 1, y0 + 1), (x0 + 20, y0 + 5),
                               resolution=m.metadata.resolution, origin=m.metadata.origin[:2])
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
}


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'vinemap' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + list(_API))
