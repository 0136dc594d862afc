"""Regenerate the README's pipeline pictures from the shipped sample tile.

    python scripts/make_figures.py          # writes docs/pipeline.png and docs/*.png

Runs the real commands (``vinemap build``, ``vinemap plan``) into a temporary
folder and puts the sample tile, the SVM's vineyard probability, the fused
obstacle probability, the occupancy map (the default traversability map) and a
planned path drawn on the image side by side.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TILE = ROOT / "vinemap" / "data" / "sample_tile.png"
START, GOAL = ("60", "380"), ("760", "760")  # pixel column, row


def run(*args: str) -> None:
    subprocess.run(["vinemap", *args], check=True, stdout=subprocess.DEVNULL)


def main() -> int:
    from vinemap.io.mapfile import map_files

    docs = ROOT / "docs"
    docs.mkdir(exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        run("build", str(TILE), "-o", str(tmp))
        run("plan", str(tmp / "sample_tile.yaml"), "--pixels", "--start", *START, "--goal", *GOAL,
            "--robot-radius", "0.5", "--planner", "both", "--overlay-image", str(tmp / "path.png"))
        files = map_files(tmp / "sample_tile.yaml")
        panels = {
            "tile": cv2.imread(str(TILE)),
            "vineyard": cv2.imread(str(files["vineyard"])),
            "obstacles": cv2.imread(str(files["obstacles"])),
            "occupancy": cv2.cvtColor(cv2.imread(str(files["image"]), cv2.IMREAD_GRAYSCALE),
                                      cv2.COLOR_GRAY2BGR),
            "path": cv2.imread(str(tmp / "path.png"))[:800],  # the tile without the legend band below it
        }
    small = {k: cv2.resize(v, (320, 320), interpolation=cv2.INTER_AREA) for k, v in panels.items()}
    for k, v in small.items():
        cv2.imwrite(str(docs / f"sample_{k}.png"), v)
    gap = np.full((320, 8, 3), 255, np.uint8)
    strip = np.concatenate([x for k in small for x in (small[k], gap)][:-1], axis=1)
    cv2.imwrite(str(docs / "pipeline.png"), strip)
    print(docs / "pipeline.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
