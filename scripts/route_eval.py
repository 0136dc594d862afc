"""The route graph of each real vineyard tile's row map, checked as the issue asks.

    python scripts/route_eval.py [--json results/routes.json] [--pairs 100]

For each training tile with vine rows (``$VINEMAP_DATA/train/*.rows.json``, default ``../shared/data/pnoa``) and
the shipped sample: ``vinemap build TILE --rows`` (the shipped models: these tiles trained them, so this checks
the graph, not the segmentation), then the route graph's counts, the corridors left out and why, its pieces,
:func:`vinemap.routes.check_route` on the map it ships with (every edge free for the 0.35 m robot, corridor
edges within 0.3 m of their mid-lines), nav2's own loader (``$VINEMAP_NAV2_LOADER``, default
``../shared/tools/nav2-route-loader/nav2_route_graphload``) on the file, and for ``--pairs`` random pairs of
corridor ends the ratio of the graph's shortest route to the grid A* distance on the inflated map.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
#: nav2's route graph loader: $VINEMAP_NAV2_LOADER, else beside the data ($VINEMAP_DATA is shared/data/pnoa)
LOADER = Path(os.environ.get("VINEMAP_NAV2_LOADER") or (
    Path(os.environ["VINEMAP_DATA"]).resolve().parents[1] if os.environ.get("VINEMAP_DATA") else ROOT.parent / "shared")
    / "tools" / "nav2-route-loader" / "nav2_route_graphload")


def main() -> int:
    from vinemap.io.mapfile import map_files, read_map
    from vinemap.io.vector import read_corridors
    from vinemap.plan import astar_searcher, free_space, xy_to_cell
    from vinemap.routes import check_route, shortest_routes

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--pairs", type=int, default=100)
    a = ap.parse_args()
    tiles = [DATA / "train" / (p.name[:-len(".rows.json")] + ".tif") for p in sorted((DATA / "train").glob("*.rows.json"))]
    tiles.append(ROOT / "vinemap" / "data" / "sample_tile.png")
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for tile in tiles:
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "vinemap", "-q", "build", str(tile), "--rows", "-o",
                                f"{tmp}/{tile.stem}"], capture_output=True, text=True)
            wall = time.perf_counter() - t
            if r.returncode:
                print(f"{tile.name}: build failed: {r.stderr.strip()}", file=sys.stderr)
                return 1
            m = read_map(Path(tmp) / tile.stem / f"{tile.stem}.yaml")
            files = map_files(m)
            doc = json.loads(files["route_geojson"].read_text())
            meta = doc["vinemap"]
            cors = read_corridors(files["rows_geojson"])
            chk = check_route(m.grid, doc, resolution=m.metadata.resolution, origin=m.metadata.origin,
                              robot_radius=meta["robot_radius_m"], corridors=cors)
            nav2 = None
            if LOADER.exists():
                lr = subprocess.run([str(LOADER), str(files["route_geojson"])], capture_output=True, text=True)
                nav2 = lr.stdout.strip() if lr.returncode == 0 else f"exit {lr.returncode}: {lr.stderr.strip()}"
            off = np.array(meta["frame_origin"])
            nodes = {f["properties"]["id"]: np.array(f["geometry"]["coordinates"]) + off
                     for f in doc["features"] if f["geometry"]["type"] == "Point"}
            edges = [(f["properties"]["startid"], f["properties"]["endid"], f["properties"]["cost"])
                     for f in doc["features"] if f["geometry"]["type"] != "Point"]
            free = free_space(m.grid, robot_radius=meta["robot_radius_m"], resolution=m.metadata.resolution)
            search = astar_searcher(free)
            rng = np.random.default_rng(0)
            ids = sorted(nodes)
            ratios, unreachable = [], 0
            for _ in range(a.pairs):
                i, j = rng.choice(ids, 2, replace=False)
                p = np.array([nodes[i], nodes[j]])
                rr, cc = xy_to_cell(p[:, 0], p[:, 1], resolution=m.metadata.resolution, origin=m.metadata.origin,
                                    shape=m.grid.shape)
                found = search((rr[0], cc[0]), (rr[1], cc[1]))
                dist = shortest_routes(edges, int(i)).get(int(j))
                if found is None or dist is None:
                    unreachable += found is not None  # the map joins them, the graph does not
                    continue
                ratios.append(dist / (found[1] * m.metadata.resolution))
            row = {"tile": tile.name, "build_rows_s": round(wall, 2), "corridors": len(cors),
                   "in_graph": len(cors) - len(meta["skipped_corridors"]), "nodes": meta["nodes"],
                   "edges": meta["edges"], "pieces": meta["components"], "check_failures": chk["failures"],
                   "nav2_loader": nav2, "pairs": len(ratios), "graph_over_astar_max": round(max(ratios), 3),
                   "graph_over_astar_median": round(float(np.median(ratios)), 3),
                   "pairs_joined_by_map_not_graph": unreachable,
                   "skipped_reasons": sorted({s["reason"] for s in meta["skipped_corridors"]})}
            print(json.dumps(row))
            out.append(row)
    if a.json:
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
