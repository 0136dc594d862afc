"""Score the row stage on the three real vineyard tiles, with held-out segmentation.

    python scripts/rows_eval.py --models DIR --json results/rows.json [--pictures docs/]   # DIR: map_eval.py's --cache
    python scripts/rows_eval.py --vineyard-only --models ~/.cache/vinemap-loto --json results/rows-vineyard-only.json

For each tile with hand-drawn rows (``$VINEMAP_DATA/train/NAME.rows.json``):
the map is built exactly as ``vinemap build NAME.tif --rows`` builds it, but
with the shipped recipe trained on the *other* tiles, so the segmentation never
saw the tile: the held-out 2-class SVMs and fusion stage of
``scripts/map_eval.py`` (SVMs trained into ``--models`` when missing, the
same folder as its ``--cache``; the stage with the shipped threshold and rule settings), or with ``--vineyard-only`` the held-out
2-class SVMs of ``scripts/loto_models.py`` (trained first when missing).
The map ``build --rows`` writes (the row grid in the row parcels, the default
map elsewhere) is then scored with ``vinemap.rows.score_rows`` (the same code
as ``vinemap evaluate --rows-truth``): corridors passable, and entered (both
ends in the map's largest free area).  Pooled figures sum the per-tile counts;
medians run over all labelled parcels.  The row stage's own settings were
chosen on these same three tiles (there are no other row labels), so they are
not held out.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))


def main() -> int:
    from vinemap.io.image import open_raster, read_mask
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map
    from vinemap.rows import RowOptions, read_rows_truth, score_rows
    from vinemap.traversability import load_traversability

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", type=Path, required=True, help="folder of the leave-one-tile-out models")
    ap.add_argument("--json", type=Path, help="write the scores here")
    ap.add_argument("--pictures", type=Path, help="write NAME_rows.png pictures here")
    ap.add_argument("--vineyard-only", action="store_true",
                    help="score build --rows --vineyard-only instead of the default build --rows")
    a = ap.parse_args()
    truths = sorted((DATA / "train").glob("*.rows.json"))
    if not truths:
        print(f"no *.rows.json in {DATA / 'train'} (set VINEMAP_DATA)", file=sys.stderr)
        return 1
    if a.vineyard_only:
        # trains the held-out models that are missing (or of an older format), keeps the others
        subprocess.run([sys.executable, str(ROOT / "scripts" / "loto_models.py"), "--out", str(a.models)], check=True)
    if not a.vineyard_only:
        sys.path.insert(0, str(ROOT / "scripts"))
        from map_eval import fold_models, load_tiles

        a.models.mkdir(parents=True, exist_ok=True)
        all_tiles = load_tiles()
    per_tile, parcels = {}, []
    totals = {"row_hit": [0, 0], "corridor_free": [0, 0], "corridor_passable": [0, 0], "corridor_entered": [0, 0],
              "pattern_area": [0, 0]}
    for tpath in truths:
        name = tpath.name[: -len(".rows.json")]
        source = open_raster(DATA / "train" / f"{name}.tif")
        mask = read_mask(DATA / "train" / f"{name}_mask.png", (source.height, source.width))
        t0 = time.perf_counter()
        if a.vineyard_only:
            model, fusion = load_model(a.models / f"{name}.npz"), None
        else:
            model, fusion = fold_models(a.models, all_tiles, name, load_traversability().info.get("recipe"))
        built = build_map(source, model, MapOptions(), rows=RowOptions(), name=name, traversability=fusion)
        seconds = time.perf_counter() - t0
        # scored on the map build --rows writes (the row grid in its parcels, the default map elsewhere)
        s = score_rows(built.rows, read_rows_truth(tpath), resolution=built.metadata.resolution, mask=mask,
                       grid=built.grid)
        for k in ("row_hit", "corridor_free", "corridor_passable", "corridor_entered"):
            totals[k][0] += s["counts"][k][0]
            totals[k][1] += s["counts"][k][1]
        totals["pattern_area"][0] += s["pattern_area"][0]
        totals["pattern_area"][1] += s["pattern_area"][1]
        parcels += [dict(p, tile=name) for p in s["parcels"]]
        per_tile[name] = {k: s[k] for k in ("median_azimuth_error_deg", "median_spacing_error", "row_hit",
                                            "corridor_free", "corridor_passable", "corridor_entered", "pattern_area_share",
                                            "n_parcels",
                                            "n_detected", "corridors", "row_points")}
        per_tile[name]["build_s"] = round(seconds, 2)
        per_tile[name]["parcels"] = s["parcels"]
        if a.pictures:
            from vinemap.io.image import encode_png

            a.pictures.mkdir(parents=True, exist_ok=True)
            (a.pictures / f"{name}_rows.png").write_bytes(encode_png(built.pictures["rows"]))
        print(f"{name}: azimuth {s['median_azimuth_error_deg']:.2f} deg, spacing {100 * s['median_spacing_error']:.1f} %, "
              f"row hit {s['row_hit'] if s['row_hit'] is None else round(s['row_hit'], 3)}, "
              f"corridor free {s['corridor_free']:.3f}, passable {s['corridor_passable']:.3f}, "
              f"entered {s['corridor_entered']:.3f} "
              f"({s['corridors']}), pattern area {s['pattern_area_share']:.3f}, {seconds:.1f} s", flush=True)

    def share(k):
        n, d = totals[k]
        return n / d if d else None

    labelled = [p for p in parcels if p["pattern"] != "unclear" and "azimuth_deg" in p]

    def med(key):
        return float(np.median([np.inf if p.get(key) is None else p[key] for p in labelled]))

    pooled = {"median_azimuth_error_deg": med("azimuth_error_deg"), "median_spacing_error": med("spacing_error"),
              "row_hit": share("row_hit"), "corridor_free": share("corridor_free"),
              "corridor_passable": share("corridor_passable"), "corridor_entered": share("corridor_entered"),
              "pattern_area_share": share("pattern_area"),
              "counts": totals, "n_parcels": len(labelled),
              "n_detected": sum(p.get("azimuth_error_deg") is not None for p in labelled)}
    print("pooled: " + ", ".join(f"{k} {v:.3f}" for k, v in pooled.items() if isinstance(v, float)))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"pooled": pooled, "per_tile": per_tile}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
