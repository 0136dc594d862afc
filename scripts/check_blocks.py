"""The default map of each real tile built in 512 px blocks against the tile processed whole.

    python scripts/check_blocks.py

Prints, per tile (the four PNOA training GeoTIFFs, found through ``VINEMAP_DATA``, default
``../shared/data/pnoa``, and the shipped sample), how many grid cells and picture pixels differ.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))


def main() -> int:
    from vinemap.io.image import GeoTiffRaster, read_tile
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map
    from vinemap.traversability import load_traversability

    model, fus = load_model(), load_traversability()
    for p in sorted((DATA / "train").glob("*.tif")) + [ROOT / "vinemap" / "data" / "sample_tile.png"]:
        whole = build_map(read_tile(p), model, MapOptions(), traversability=fus)
        if p.suffix == ".tif":
            with GeoTiffRaster(p) as src:
                b = build_map(src, model, MapOptions(), traversability=fus, block_size=512)
        else:
            b = build_map(read_tile(p), model, MapOptions(), traversability=fus, block_size=512)
        # palette-index and grey pictures are (M, N), the overlay (M, N, 3) RGB
        pics = {}
        for k, w in whole.pictures.items():
            diff = b.pictures[k] != w
            pics[k] = int(np.count_nonzero(diff.any(-1) if diff.ndim == 3 else diff))
        print(f"{p.name}: grid cells differing {int((b.grid != whole.grid).sum())} of {whole.grid.size}; "
              f"picture pixels differing {pics}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
