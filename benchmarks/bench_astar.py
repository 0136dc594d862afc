"""Grid A*: the compiled kernel against the plain-Python search, on a real 5 MP traversability map.

    python benchmarks/bench_astar.py --json results/bench_astar.json

The map is built (default traversability map) from a 5 MP raster made by
mirroring the shipped sample tile (PNOA 2020 (c) IGN Espana / ITACyL) 3 x 3
and cropping to 2236 x 2236 px, inflated for a 0.3 m robot.  The same seeded
start/goal pairs (in the largest free component) are searched by both;
paths and expanded-cell counts must be identical.  Then the whole
``vinemap check MAP.yaml`` command (10 pairs, A* and RRTConnect), wall time,
best of 2, start-up included.
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def mosaic_5mp(path: Path) -> None:
    import cv2

    tile = cv2.imread(str(ROOT / "vinemap" / "data" / "sample_tile.png"))
    row = np.concatenate([tile, tile[:, ::-1], tile], 1)
    big = np.concatenate([row, row[::-1], row], 0)[:2236, :2236]
    cv2.imwrite(str(path), big)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--queries", type=int, default=10)
    a = ap.parse_args()
    from vinemap.io.mapfile import read_map
    from vinemap.planning.search import GridGraph as _GridGraph, free_components, free_space

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        mosaic_5mp(tmp / "t5.png")
        subprocess.run(["vinemap", "build", str(tmp / "t5.png"), "-o", str(tmp), "--resolution", "0.25",
                        "--origin", "0", "0", "-q"], check=True, stdout=subprocess.DEVNULL)
        m = read_map(tmp / "t5.yaml")
        free = free_space(m.grid, robot_radius=0.3, resolution=0.25)
        labels, sizes = free_components(free)
        cells = np.flatnonzero(labels.ravel() == 1)  # the largest component
        w = free.shape[1]
        rng = np.random.default_rng(0)
        pairs = [tuple((int(i) // w, int(i) % w) for i in rng.choice(cells, 2, replace=False))
                 for _ in range(a.queries)]
        graph = _GridGraph(free)
        graph.search(*pairs[0])  # load (or compile) the kernel
        t0 = time.perf_counter()
        fast = [graph.search(s, g) for s, g in pairs]
        t_fast = time.perf_counter() - t0
        t0 = time.perf_counter()
        plain = [graph.search_python(s, g) for s, g in pairs]
        t_plain = time.perf_counter() - t0
        assert fast == plain, "the compiled search differs from the Python one"
        expanded = [e for _, e in fast]
        walls = []
        for _ in range(2):
            t0 = time.perf_counter()
            r = subprocess.run(["vinemap", "check", str(tmp / "t5.yaml"), "--robot-radius", "0.3"],
                               capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
        verdict = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr.strip()
    out = {
        "machine": platform.processor() or platform.machine(), "python": sys.version.split()[0],
        "map_cells": int(free.size), "queries": a.queries, "expanded_total": int(sum(expanded)),
        "compiled_s": t_fast, "python_s": t_plain, "ratio": t_plain / t_fast,
        "identical": True, "check_wall_s": walls, "check_result": verdict,
    }
    print(f"A* on a {free.shape[1]} x {free.shape[0]} map (0.3 m robot), {a.queries} queries, "
          f"{sum(expanded)} cells expanded in all; paths and counts identical")
    print(f"  compiled {t_fast:.3f} s ({1e3 * t_fast / a.queries:.1f} ms/query)   "
          f"python {t_plain:.3f} s ({1e3 * t_plain / a.queries:.0f} ms/query)   ratio {t_plain / t_fast:.0f}x")
    print(f"vinemap check (10 pairs, A* + RRTConnect): {min(walls):.2f} s wall (best of 2); {verdict}")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
