"""Regenerate the README's row-stage pictures.

    python scripts/make_row_figures.py --models ~/.cache/vinemap-loto     # writes docs/rows_*.png

- ``docs/rows_tiles.png``: crops of ``NAME_rows.png`` of two real tiles, built
  with held-out segmentation (``scripts/rows_eval.py --pictures``): goblet
  grids and trellised rows (the trellised parcel is one the colour model
  missed and the row periodicity found).
- ``docs/rows_sample.png``: the row map of the shipped sample (``maps/rows/``)
  beside a planned path: A* from a corridor's entry to its exit, for a
  0.3 m robot, drawn on the image by ``vinemap plan --overlay-image``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CROPS = {"pnoa_0398_3-1_1": (230, 760, 110, 1010), "pnoa_0345_6-4_0": (1700, 2197, 900, 1700)}


def main() -> int:
    from vinemap.io.mapfile import map_files

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", type=Path, required=True)
    a = ap.parse_args()
    docs = ROOT / "docs"
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        subprocess.run([sys.executable, str(ROOT / "scripts" / "rows_eval.py"), "--models", str(a.models),
                        "--pictures", str(tmp)], check=True, stdout=subprocess.DEVNULL)
        panels = []
        for name, (r0, r1, c0, c1) in CROPS.items():
            im = cv2.imread(str(tmp / f"{name}_rows.png"))[r0:r1, c0:c1]
            panels.append(cv2.resize(im, None, fx=900 / im.shape[1], fy=900 / im.shape[1],
                                     interpolation=cv2.INTER_AREA))
        cv2.imwrite(str(docs / "rows_tiles.png"), np.vstack(panels))
        # a corridor of the sample's row map, planned entry to exit
        doc = json.loads(map_files(ROOT / "maps" / "rows" / "sample_tile.yaml")["rows_geojson"].read_text())
        cors = [f for f in doc["features"] if f["properties"]["kind"] == "corridor"]
        cor = max(cors, key=lambda f: f["properties"]["length_m"])
        (x0, y0), (x1, y1) = cor["geometry"]["coordinates"][0], cor["geometry"]["coordinates"][-1]
        subprocess.run(["vinemap", "plan", str(ROOT / "maps" / "rows" / "sample_tile.yaml"), "--start", str(x0), str(y0),
                        "--goal", str(x1), str(y1), "--robot-radius", "0.3", "--overlay-image", str(tmp / "path.png")],
                       check=True, stdout=subprocess.DEVNULL)
        rows = cv2.imread(str(map_files(ROOT / "maps" / "rows" / "sample_tile.yaml")["rows"]))
        path = cv2.imread(str(tmp / "path.png"))
        cv2.imwrite(str(docs / "rows_sample.png"), np.hstack([rows[120:520, 20:420], path[120:520, 20:420]]))
    print(docs / "rows_tiles.png")
    print(docs / "rows_sample.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
