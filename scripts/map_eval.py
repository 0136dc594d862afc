"""Leave-one-tile-out scores of the default map (what a robot drives on) on the four training tiles.

    python scripts/map_eval.py --cache DIR --json results/map.json

For each held-out tile the whole default recipe is retrained without it:
the 2-class SVM on the other three tiles, and the traversability stage on
those three tiles' features, each computed with an SVM trained on the two
tiles left (so no feature of a training tile comes from an SVM that saw it,
as in the shipped model).  The held-out tile is then built exactly as
``vinemap build`` does and its cells scored (:func:`vinemap.evaluate.score_map`).
Also scored, with held-out SVMs of the same recipe: the previous default
(the 2-class vineyard map, ``--vineyard-only``) and the 4-class SVM alone
(``--model vineyard-4class``: vineyard or trees occupied, road or other
free, ``--min-confidence 0``).  Trains 14 SVMs the first time (about 15 min
on 2 cores); they are kept in DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
sys.path.insert(0, str(ROOT / "scripts"))
KEYS = ("vineyard_occupied", "trees_occupied", "structure_occupied", "roads_free", "other_free", "boundary_f")


def load_tiles():
    from vinemap.io.image import read_mask, read_tile

    out = []
    for mpath in sorted((DATA / "train").glob("*_mask.png")):
        name = mpath.name[: -len("_mask.png")]
        tile = read_tile(mpath.with_name(f"{name}.png"))
        out.append((name, tile, read_mask(mpath, tile.image.shape[:2])))
    return out


def svm(cache: Path, tiles, exclude: tuple[str, ...], n_classes: int = 4):
    """The shipped SVM recipe trained on the tiles not in ``exclude`` (kept in ``cache``)."""
    from train_default_models import RECIPE

    from vinemap.descriptors import pixel_bins
    from vinemap.io.model import load_model, save_model
    from vinemap.training import TrainingTile, train_model

    path = cache / f"svm{n_classes}-without-{'+'.join(sorted(exclude))}.npz"
    if path.exists():
        return load_model(path)
    train = [TrainingTile(n, pixel_bins(t.image, RECIPE["descriptor"]), m) for n, t, m in tiles if n not in exclude]
    model, _ = train_model(train, n_classes=n_classes, gsd=0.25, **RECIPE)
    save_model(model, path, overwrite=True)
    print(f"  trained {path.name}", flush=True)
    return model


def fusion_samples(tile, mask, model, seed):
    from dataclasses import replace

    from vinemap.segment import segment_image
    from vinemap.traversability import RECIPE, training_samples

    seg = segment_image(tile.image, replace(model, smooth_sigma=0.0), valid=tile.valid)
    return training_samples(tile.image, mask, seg.vineyard, cell=RECIPE["cell"], per_class=RECIPE["per_class"],
                            rng=np.random.default_rng(seed))


def error_picture(image, mask, grid, path, width=1600):
    """Orthophoto | labels (vineyard purple, trees green, road yellow, other grey) | the map's cells:
    right obstacle black, right free white, obstacle where it should be free red, free where it should
    be an obstacle blue, void grey."""
    import cv2

    from vinemap.evaluate import OBSTACLE_LABELS

    pal = np.array([[200, 200, 200], [150, 0, 150], [0, 130, 0], [255, 200, 0], [200, 30, 30]], np.uint8)
    lab = np.full(image.shape, 90, np.uint8)
    k = mask < 5
    lab[k] = pal[mask[k]]
    obst = np.isin(mask, OBSTACLE_LABELS)
    occ = grid == 100
    err = np.full(image.shape, 255, np.uint8)
    err[occ] = 0
    err[occ & k & ~obst] = (230, 30, 30)
    err[~occ & obst] = (40, 80, 255)
    err[~k] = np.where(occ[~k, None], 60, 160)
    both = np.concatenate([image, lab, err], 1)
    s = width / both.shape[1]
    small = cv2.resize(both, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
    cv2.imwrite(str(path), small[:, :, ::-1])


def fold_models(cache: Path, tiles, held: str):
    """The default recipe without tile ``held``: (2-class SVM, fusion stage), SVMs trained when missing.

    The fusion stage is fitted every time (it is cheap) on the other tiles' features, each from an
    SVM that saw neither that tile nor ``held``; it is also saved as ``fusion-without-HELD.npz``.
    """
    from vinemap.traversability import fit_fusion, save_traversability, svm_fingerprint

    model = svm(cache, tiles, (held,), n_classes=2)
    Xs, ys = [], []
    for j, (n, t, m) in enumerate(tiles):
        if n == held:
            continue
        inner = svm(cache, tiles, tuple(sorted((held, n))), n_classes=2)
        X, y = fusion_samples(t, m, inner, seed=j)
        Xs.append(X)
        ys.append(y)
    fus = fit_fusion(np.concatenate(Xs), np.concatenate(ys), svm_sha256=svm_fingerprint(model))
    save_traversability(fus, cache / f"fusion-without-{held}.npz", overwrite=True)
    return model, fus


def pooled(scores: list[dict]) -> dict:
    out = {}
    for k in KEYS[:5]:
        c = k.split("_")[0]
        den = sum(s["cells"][c] for s in scores)
        out[k] = sum(s[k] * s["cells"][c] for s in scores if s[k] is not None) / den if den else None
    # boundary: pooled edge-pixel counts
    tp_p = sum(s["boundary_precision"] * s["predicted_edge_px"] for s in scores)
    n_p = sum(s["predicted_edge_px"] for s in scores)
    tp_r = sum(s["boundary_recall"] * s["true_edge_px"] for s in scores)
    n_t = sum(s["true_edge_px"] for s in scores)
    p, r = tp_p / max(n_p, 1), tp_r / max(n_t, 1)
    out["boundary_f"] = 2 * p * r / (p + r) if p + r else 0.0
    return out


def main() -> int:
    from vinemap.evaluate import score_map
    from vinemap.pipeline import MapOptions, build_map
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cache", type=Path, required=True, help="folder for the held-out models")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--tolerance", type=float, default=2.0, help="boundary tolerance (m)")
    ap.add_argument("--no-baselines", action="store_true",
                    help="score only the default map (not --vineyard-only and the 4-class SVM)")
    ap.add_argument("--pictures", type=Path, default=None,
                    help="write NAME_map.png per held-out tile: orthophoto | labels | map errors")
    a = ap.parse_args()
    a.cache.mkdir(parents=True, exist_ok=True)
    tiles = load_tiles()
    names = [n for n, _, _ in tiles]
    results = {"default": []} if a.no_baselines else {"default": [], "vineyard-2class": [], "svm-4class": []}
    per_tile = []
    for i, (held, tile, mask) in enumerate(tiles):
        model, fus = fold_models(a.cache, tiles, held)
        row = {"tile": held}
        built = build_map(tile, model, MapOptions(), traversability=fus)
        row["default"] = score_map(built.grid, mask, resolution=0.25, tolerance_m=a.tolerance)
        if a.pictures:
            a.pictures.mkdir(parents=True, exist_ok=True)
            error_picture(tile.image, mask, built.grid, a.pictures / f"{held}_map.png")
        if a.no_baselines:
            for k in results:
                results[k].append(row[k])
            per_tile.append(row)
            print(f"{held}: default " + " ".join("-" if row["default"][q] is None else f"{row['default'][q]:.3f}"
                                                 for q in KEYS), flush=True)
            continue
        row["vineyard-2class"] = score_map(build_map(tile, model, MapOptions()).grid, mask, resolution=0.25,
                                           tolerance_m=a.tolerance)
        four = svm(a.cache, tiles, (held,), n_classes=4)
        row["svm-4class"] = score_map(build_map(tile, four, MapOptions(min_confidence=0.0)).grid, mask,
                                      resolution=0.25, tolerance_m=a.tolerance)
        for k in results:
            results[k].append(row[k])
        per_tile.append(row)
        print(f"{held}: " + "  ".join(f"{k} " + " ".join("-" if row[k][q] is None else f"{row[k][q]:.3f}"
                                                        for q in KEYS) for k in results), flush=True)
    pool = {k: pooled(v) for k, v in results.items()}
    print("pooled (columns: " + ", ".join(KEYS) + ")")
    for k, v in pool.items():
        print(f"  {k:<16}" + " ".join(f"{v[q]:.3f}" for q in KEYS))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"tiles": names, "tolerance_m": a.tolerance, "per_tile": per_tile,
                                      "pooled": pool}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
