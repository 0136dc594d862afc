"""Coverage routes on the sample and the three vineyard training tiles: `vinemap cover` with a 0.35 m robot and a
1.5 m turning radius, checked with `vinemap check --route`; writes results/cover.json.

    python scripts/cover_eval.py --maps DIR [--json results/cover.json]

DIR holds one built row map per tile (``vinemap build TILE.tif --rows -o DIR/NAME``, NAME.yaml inside); tiles
whose map is missing are built there first (the shipped models).  The sample's map is maps/rows/sample_tile.yaml.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
TILES = ("pnoa_0345_6-4_0", "pnoa_0398_3-1_0", "pnoa_0398_3-1_1")


def _vinemap(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "vinemap", *map(str, args)], capture_output=True, text=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--maps", type=Path, required=True, help="folder of the built row maps (built when missing)")
    ap.add_argument("--json", type=Path, default=ROOT / "results" / "cover.json")
    ap.add_argument("--robot-radius", type=float, default=0.35)
    ap.add_argument("--turn-radius", type=float, default=1.5)
    ap.add_argument("--turns", choices=("dubins", "reeds-shepp"), default="dubins")
    args = ap.parse_args(argv)
    maps = {"sample_tile": ROOT / "maps" / "rows" / "sample_tile.yaml"}
    for t in TILES:
        y = args.maps / t / f"{t}.yaml"
        if not y.is_file():
            r = _vinemap("build", DATA / "train" / f"{t}.tif", "--rows", "-o", args.maps / t, "--overwrite")
            if r.returncode:
                raise SystemExit(f"build {t}: {r.stderr.strip()}")
        maps[t] = y
    out = {"robot_radius_m": args.robot_radius, "turn_radius_m": args.turn_radius, "turns": args.turns, "tiles": {}}
    for name, y in maps.items():
        base = args.maps / "cover" / name
        t0 = time.perf_counter()
        r = _vinemap("cover", y, "--robot-radius", args.robot_radius, "--turn-radius", args.turn_radius,
                     "--turns", args.turns, "-o", base, "--overwrite", "--json")
        wall = time.perf_counter() - t0
        if not r.stdout.strip():
            raise SystemExit(f"cover {name}: {r.stderr.strip()}")
        rep = json.loads(r.stdout)
        chk = _vinemap("check", y, "--route", base.with_suffix(".geojson"), "--robot-radius", args.robot_radius,
                       "--pairs", "0")
        reasons: dict = {}
        for s in rep["corridors"]["skipped"]:
            reasons[s["reason"]] = reasons.get(s["reason"], 0) + 1
        out["tiles"][name] = {
            "corridors": rep["corridors"]["total"], "covered": rep["corridors"]["covered"],
            "coverage": rep["corridors"]["coverage"], "drivable": rep["corridors"]["drivable"],
            "drivable_coverage": rep["corridors"]["drivable_coverage"], "not_covered_reasons": reasons,
            "length_m": rep["length_m"], "corridor_length_m": rep["corridor_length_m"],
            "outside_share": rep["outside_share"], "lower_bound_m": rep["lower_bound_m"], "ratio": rep["ratio"],
            "ends_bound_m": rep["ends_bound_m"], "ends_ratio": rep["ends_ratio"],
            "legs": rep["legs"], "sharp_transfers": rep["sharp_transfers"],
            "check_route": chk.stdout.strip().splitlines()[-1] if chk.stdout.strip() else chk.stderr.strip(),
            "check_route_exit": chk.returncode, "cover_exit": r.returncode, "cover_wall_s": round(wall, 2),
            "ok": rep["corridors"]["coverage"] >= 0.95 and chk.returncode == 0 and rep["ratio"] is not None
            and rep["ratio"] <= 1.2 and wall < 10.0,
        }
        print(name, json.dumps(out["tiles"][name]), flush=True)
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
