"""Another light, the same map: each training tile under five global changes of its bands, against its own map.

    python scripts/shift_eval.py --cache DIR --json results/shifts.json --pictures DIR

The changes are those another flight, camera or year brings, each applied to
the 8-bit RGB bands (:data:`SHIFTS`): darker (``v * 0.85``), brighter
midtones (``255 (v / 255)^0.8``), warmer (red * 1.08, blue * 0.92), softer
(a Gaussian blur of 0.8 px per band) and JPEG at quality 60.  Each tile is
built with the default recipe trained without it (the held-out models of
``scripts/map_eval.py``, kept in ``--cache``, with the shipped stage's threshold
and rule settings), unshifted and under each
change; printed are the share of the tile's cells equal to the unshifted
map's and the pooled held-out scores under each change (and how far they move).
With ``--shipped`` the shipped models build every tile instead (cells equal
only: those models saw the tiles).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _u8(a):
    return np.clip(np.rint(a), 0, 255).astype(np.uint8)


def darker(v):
    return _u8(v.astype(np.float64) * 0.85)


def brighter_midtones(v):
    return _u8(255 * (v.astype(np.float64) / 255) ** 0.8)


def warmer(v):
    out = v.astype(np.float64)
    out[..., 0] *= 1.08
    out[..., 2] *= 0.92
    return _u8(out)


def softer(v):
    return np.stack([_u8(cv2.GaussianBlur(v[..., c].astype(np.float64), (0, 0), 0.8)) for c in range(3)], axis=-1)


def jpeg60(v):
    ok, data = cv2.imencode(".jpg", np.ascontiguousarray(v[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 60])
    assert ok
    return np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])


#: name -> function of an (H, W, 3) uint8 RGB image
SHIFTS = {"darker x0.85": darker, "midtones ^0.8": brighter_midtones, "warmer R x1.08 B x0.92": warmer,
          "blur 0.8 px": softer, "JPEG q60": jpeg60}


def shifted(tile, fn):
    return replace(tile, image=fn(tile.image))


def picture(original, shifted_tile, grid0, grid1, path, width=1800):
    """The orthophoto | the shifted orthophoto | the shifted tile's map | the map (cells that differ red on both)."""
    def cells(g, other):
        rgb = np.where(g[..., None] > 0, 0, 255).astype(np.uint8).repeat(3, -1)
        rgb[g < 0] = (128, 128, 128)
        rgb[g != other] = (230, 40, 40)
        return rgb

    both = np.concatenate([original.image, shifted_tile.image, cells(grid1, grid0), cells(grid0, grid1)], axis=1)
    s = width / both.shape[1]
    cv2.imwrite(str(path), cv2.resize(both, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)[..., ::-1])


def main() -> int:
    from map_eval import KEYS, fold_models, load_tiles, pooled

    from vinemap.evaluate import score_map
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map
    from vinemap.traversability import load_traversability

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, help="folder of the held-out models (scripts/map_eval.py)")
    ap.add_argument("--shipped", action="store_true", help="build with the shipped models (cells equal only)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--pictures", type=Path, default=None,
                    help="NAME_SHIFT.png: the tile, the shifted tile, its map, the map")
    a = ap.parse_args()
    if not a.shipped and a.cache is None:
        ap.error("give --cache DIR (held-out models) or --shipped")
    tiles = load_tiles()
    equal = {k: {} for k in SHIFTS}
    scores = {k: [] for k in ("unshifted", *SHIFTS)}
    for held, tile, mask in tiles:
        if a.shipped:
            model, fus = load_model(), load_traversability()
        else:
            a.cache.mkdir(parents=True, exist_ok=True)
            model, fus = fold_models(a.cache, tiles, held, load_traversability().info.get("recipe"))
        base = build_map(tile, model, MapOptions(), traversability=fus).grid
        scores["unshifted"].append(score_map(base, mask, resolution=0.25))
        ok = tile.valid
        line = []
        for k, fn in SHIFTS.items():
            st = shifted(tile, fn)
            grid = build_map(st, model, MapOptions(), traversability=fus).grid
            equal[k][held] = float(np.mean(grid[ok] == base[ok]))
            scores[k].append(score_map(grid, mask, resolution=0.25))
            line.append(f"{k} {equal[k][held]:.3f}")
            if a.pictures:
                a.pictures.mkdir(parents=True, exist_ok=True)
                picture(tile, st, base, grid, a.pictures / f"{held}_{k.split()[0].lower()}.png")
        print(f"{held}: cells equal: " + "; ".join(line), flush=True)
    out = {"cells_equal": equal, "models": "shipped" if a.shipped else "held-out"}
    if not a.shipped:
        pool = {k: pooled(v) for k, v in scores.items()}
        out["pooled"] = pool
        print("pooled held-out scores (columns: " + ", ".join(KEYS) + "; worst move from unshifted)")
        for k, v in pool.items():
            move = max(abs(v[q] - pool["unshifted"][q]) for q in KEYS if v[q] is not None)
            print(f"  {k:<24}" + " ".join(f"{v[q]:.3f}" for q in KEYS) + ("" if k == "unshifted" else f"  {move:.3f}"))
    print("worst cells equal per shift: " + "; ".join(f"{k} {min(v.values()):.3f}" for k, v in equal.items()))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
