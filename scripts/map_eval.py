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
#: the SVMs normalise every raster (vinemap.photometric)
PHOTOMETRIC = True
#: the fusion stage also learns from this many copies of each training tile under another light
#: (vinemap.photometric.augment)
FUSION_COPIES = 2
KEYS = ("vineyard_occupied", "trees_occupied", "structure_occupied", "roads_free", "other_free", "boundary_f")


def load_tiles():
    from vinemap.io.image import read_mask, read_tile

    out = []
    for mpath in sorted((DATA / "train").glob("*_mask.png")):
        name = mpath.name[: -len("_mask.png")]
        tile = read_tile(mpath.with_name(f"{name}.png"))
        out.append((name, tile, read_mask(mpath, tile.image.shape[:2])))
    return out


def training_tiles(tiles, descriptor, normalise=False):
    """(TrainingTiles, photometric reference or None): with ``normalise`` each tile normalised onto the
    tiles' mean light (:mod:`vinemap.photometric`), as the model trained on them then normalises every raster."""
    from vinemap.descriptors import pixel_bins
    from vinemap.photometric import band_log_quantiles, normalise_image, reference_of
    from vinemap.training import TrainingTile

    ref = reference_of([band_log_quantiles(t) for _, t, _ in tiles]) if normalise else None
    out = []
    for n, t, m in tiles:
        m = m.copy()
        m[~t.valid] = 255
        out.append(TrainingTile(n, pixel_bins(normalise_image(t.image, t.valid, ref), descriptor), m))
    return out, ref


def svm(cache: Path, tiles, exclude: tuple[str, ...], n_classes: int = 4):
    """The shipped SVM recipe trained on the tiles not in ``exclude`` (kept in ``cache``)."""
    from train_default_models import RECIPE

    from vinemap.io.model import load_model, save_model
    from vinemap.training import train_model

    path = cache / f"svm{n_classes}-without-{'+'.join(sorted(exclude))}.npz"
    if path.exists():
        model = load_model(path)
        if (model.photometric is not None) == PHOTOMETRIC:  # else a cache of another recipe: train anew
            return model
    train, ref = training_tiles([(n, t, m) for n, t, m in tiles if n not in exclude], RECIPE["descriptor"], PHOTOMETRIC)
    model, _ = train_model(train, n_classes=n_classes, gsd=0.25, photometric=ref, **RECIPE)
    save_model(model, path, overwrite=True)
    print(f"  trained {path.name}", flush=True)
    return model


def fusion_samples_augmented(tile, mask, model, seed, copies=None):
    """:func:`fusion_samples` of the tile and of ``copies`` (default :data:`FUSION_COPIES`) copies of it
    under another light, stacked."""
    from dataclasses import replace

    from vinemap.photometric import augment

    rng = np.random.default_rng(1000 + seed)
    parts = [fusion_samples(tile, mask, model, seed)]
    for k in range(FUSION_COPIES if copies is None else copies):
        parts.append(fusion_samples(replace(tile, image=augment(tile.image, rng)), mask, model, 100 + 10 * seed + k))
    return np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts])


def fusion_samples(tile, mask, model, seed):
    from dataclasses import replace

    from vinemap.photometric import normalise_image
    from vinemap.segment import segment_image
    from vinemap.traversability import RECIPE, training_samples

    image = normalise_image(tile.image, tile.valid, model.photometric)  # as build_map reads the tile
    seg = segment_image(image, replace(model, smooth_sigma=0.0), valid=tile.valid)
    return training_samples(image, mask, seg.vineyard, cell=RECIPE["cell"], per_class=RECIPE["per_class"],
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


def _without(*names) -> tuple[str, ...]:
    return tuple(sorted(n for n in names if n is not None))


def fold_samples(cache: Path, tiles, held: str | None) -> dict:
    """Fusion training samples of every tile but ``held`` (and of its copies under another light):
    NAME -> (X, labels), each tile's features from an SVM that saw neither that tile nor ``held`` (SVMs
    trained when missing)."""
    out = {}
    for j, (n, t, m) in enumerate(tiles):
        if n != held:
            out[n] = fusion_samples_augmented(t, m, svm(cache, tiles, _without(held, n), n_classes=2), j)
    return out


def fold_models(cache: Path, tiles, held: str, recipe: dict | None = None, samples: dict | None = None):
    """The default recipe without tile ``held``: (2-class SVM, fusion stage), SVMs trained when missing.

    The fusion stage is fitted every time (it is cheap) on the other tiles' samples
    (:func:`fold_samples`) with the fusion ``recipe`` (default: the shipped one); it is also saved as
    ``fusion-without-HELD.npz``.
    """
    from vinemap.traversability import fit_fusion, save_traversability, svm_fingerprint

    model = svm(cache, tiles, (held,), n_classes=2)
    samples = fold_samples(cache, tiles, held) if samples is None else samples
    Xs, ys = zip(*samples.values())
    fus = fit_fusion(np.concatenate(Xs), np.concatenate(ys), recipe=recipe, svm_sha256=svm_fingerprint(model))
    save_traversability(fus, cache / f"fusion-without-{held}.npz", overwrite=True)
    return model, fus


#: what the nested evaluation chooses for each held-out tile, on the other three tiles only: the
#: obstacle threshold, the bright-ground rule's luminance and the track rule's contrast (the grid
#: holds the shipped values)
NESTED_GRID = {"threshold": (0.35, 0.40, 0.45, 0.50, 0.55), "ground_luminance": (0.35, 0.40, 0.45),
               "track_contrast": (0.03, 0.04, 0.05)}
#: then, with those chosen, the structure rule (vinemap.structures): off, or each edge x growth setting
STRUCTURE_GRID = {"edge": (0.06, 0.08, 0.12), "grow_m": (2.0, 4.0, 6.0), "min_area": (2.0, 8.0)}


def _setting_recipe(lum: float, contrast: float, threshold: float) -> dict:
    from vinemap.traversability import GroundRule
    from vinemap.tracks import TrackRule

    return {"threshold": threshold, "ground": GroundRule(luminance=lum).to_dict(),
            "tracks": {**TrackRule().__dict__, "contrast": contrast}}


def grid_map(tile, model, fus, pobs=None):
    """``vinemap build``'s default map of a tile in memory from its obstacle probability (as build_map)."""
    from dataclasses import replace

    from vinemap.occupancy import FREE, OCCUPIED, UNKNOWN, remove_specks
    from vinemap.segment import segment_image
    from vinemap.traversability import obstacle_probability

    if pobs is None:
        from vinemap.photometric import normalised_source

        tile = normalised_source(tile, model)
        seg = segment_image(tile.image, replace(model, smooth_sigma=0.0), valid=tile.valid)
        pobs = obstacle_probability(tile.image, seg.vineyard, fus, resolution=0.25, valid=tile.valid)
    grid = np.where(pobs >= np.float32(fus.threshold), OCCUPIED, FREE).astype(np.int8)
    grid[~tile.valid | np.isnan(pobs)] = UNKNOWN
    return remove_specks(grid, 16), pobs  # the default --min-area 1 m² at 0.25 m/px


def nested_choice(cache: Path, tiles, held: str, samples: dict, tolerance: float = 2.0):
    """The setting of :data:`NESTED_GRID` that the tiles other than ``held`` choose: for each of them (the
    inner held-out tile) the fusion stage is fitted on the other two's samples and the inner tile's map
    scored; the setting with the best mean of the pooled measures (:data:`KEYS`, structures where labelled)
    wins.  ``held`` takes no part (None: every tile is an inner tile in turn, as for the shipped stage).  Returns (recipe, table of every setting's pooled inner scores)."""
    from dataclasses import replace

    from vinemap.evaluate import score_map
    from vinemap.segment import segment_image
    from vinemap.tracks import TrackRule
    from vinemap.traversability import GroundRule, fit_fusion, obstacle_probability

    inner_names = [n for n, _, _ in tiles if n != held]
    scores: dict[tuple, list] = {}
    inner_ctx = []
    for inner in inner_names:
        _, tile, mask = next(x for x in tiles if x[0] == inner)
        model = svm(cache, tiles, _without(held, inner), n_classes=2)
        from vinemap.photometric import normalised_source

        tile = normalised_source(tile, model)  # as build_map reads it
        seg = segment_image(tile.image, replace(model, smooth_sigma=0.0), valid=tile.valid)
        Xs, ys = zip(*(samples[n] for n in inner_names if n != inner))
        X, y = np.concatenate(Xs), np.concatenate(ys)
        base = fit_fusion(X, y)  # the ensemble; the settings below change only the rules and the threshold
        inner_ctx.append((tile, mask, seg, base))
        for lum in NESTED_GRID["ground_luminance"]:
            for con in NESTED_GRID["track_contrast"]:
                r = _setting_recipe(lum, con, 0.5)
                fus = replace(base, ground=GroundRule.from_dict(r["ground"]), tracks=TrackRule.from_dict(r["tracks"]))
                pobs = obstacle_probability(tile.image, seg.vineyard, fus, resolution=0.25, valid=tile.valid)
                for thr in NESTED_GRID["threshold"]:
                    grid, _ = grid_map(tile, model, replace(fus, threshold=thr), pobs)
                    scores.setdefault((lum, con, thr), []).append(
                        score_map(grid, mask, resolution=0.25, tolerance_m=tolerance))
    table = []
    for (lum, con, thr), sc in scores.items():
        pool = pooled(sc)
        vals = [pool[k] for k in KEYS if pool[k] is not None]
        table.append({"ground_luminance": lum, "track_contrast": con, "threshold": thr, "pooled": pool,
                      "mean": float(np.mean(vals))})
    best = max(table, key=lambda r: r["mean"])
    recipe = _setting_recipe(best["ground_luminance"], best["track_contrast"], best["threshold"])
    recipe["structures"], stable = _structure_choice(inner_ctx, recipe, tolerance)
    return recipe, table + stable


def _structure_choice(inner_ctx, recipe: dict, tolerance: float):
    """The structure rule (a :data:`STRUCTURE_GRID` setting, or None: no rule) with the best mean of the
    pooled measures over the inner tiles of :func:`nested_choice`, the other settings fixed to ``recipe``'s.
    Each inner map is the stage's without the rule, its structures then occupied as
    :func:`vinemap.traversability.obstacle_probability` does last."""
    from dataclasses import replace

    from vinemap.evaluate import score_map
    from vinemap.structures import StructureRule, structure_mask
    from vinemap.tracks import TrackRule
    from vinemap.traversability import GroundRule

    settings = [None] + [StructureRule(edge=e, grow_m=g, min_area=a) for e in STRUCTURE_GRID["edge"]
                         for g in STRUCTURE_GRID["grow_m"] for a in STRUCTURE_GRID["min_area"]]
    scores: dict[int, list] = {i: [] for i in range(len(settings))}
    for tile, mask, seg, base in inner_ctx:
        fus = replace(base, ground=GroundRule.from_dict(recipe["ground"]), tracks=TrackRule.from_dict(recipe["tracks"]),
                      threshold=recipe["threshold"], structures=None)
        from vinemap.traversability import obstacle_probability

        pobs = obstacle_probability(tile.image, seg.vineyard, fus, resolution=0.25, valid=tile.valid)
        pre = obstacle_probability(tile.image, seg.vineyard, replace(fus, ground=None, orchard=None),
                                   resolution=0.25, valid=tile.valid) >= np.float32(fus.threshold)
        for i, rule in enumerate(settings):
            p = pobs
            if rule is not None:
                p = pobs.copy()
                p[structure_mask(tile.image, rule, resolution=0.25, obstacle=pre, valid=tile.valid)] = 1.0
            grid, _ = grid_map(tile, None, fus, p)
            scores[i].append(score_map(grid, mask, resolution=0.25, tolerance_m=tolerance))
    table = []
    for i, rule in enumerate(settings):
        pool = pooled(scores[i])
        vals = [pool[k] for k in KEYS if pool[k] is not None]
        table.append({"structures": None if rule is None else {"edge": rule.edge, "grow_m": rule.grow_m,
                                                                "min_area": rule.min_area},
                      "pooled": pool, "mean": float(np.mean(vals))})
    best = max(range(len(settings)), key=lambda i: table[i]["mean"])
    return (None if settings[best] is None else settings[best].to_dict()), table


def pooled(scores: list[dict]) -> dict:
    out = {}
    for k in KEYS[:5]:
        c = k.split("_")[0]
        den = sum(s["cells"][c] for s in scores if s[k] is not None)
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
                    help="write NAME_map.png per held-out tile: orthophoto | labels | map errors (nested)")
    ap.add_argument("--no-nested", action="store_true",
                    help="score only the shipped settings (chosen on all four tiles: optimistic), not the nested "
                         "choice (which takes about 20 minutes)")
    a = ap.parse_args()
    a.cache.mkdir(parents=True, exist_ok=True)
    tiles = load_tiles()
    names = [n for n, _, _ in tiles]
    from vinemap.traversability import load_traversability

    shipped = load_traversability().info.get("recipe")  # the settings the shipped stage was fitted with
    kinds = ([] if a.no_nested else ["nested"]) + ["shipped-settings"] + (
        [] if a.no_baselines else ["vineyard-2class", "svm-4class"])
    results = {k: [] for k in kinds}
    per_tile = []
    for i, (held, tile, mask) in enumerate(tiles):
        samples = fold_samples(a.cache, tiles, held)
        row = {"tile": held}
        if not a.no_nested:
            recipe, table = nested_choice(a.cache, tiles, held, samples, a.tolerance)
            row["chosen"] = {"threshold": recipe["threshold"], "ground_luminance": recipe["ground"]["luminance"],
                             "track_contrast": recipe["tracks"]["contrast"],
                             "structures": recipe["structures"] and {k: recipe["structures"][k]
                                                                     for k in ("edge", "grow_m", "min_area")}}
            row["inner_table"] = table
            model, fus = fold_models(a.cache, tiles, held, recipe, samples)
            built = build_map(tile, model, MapOptions(), traversability=fus)
            row["nested"] = score_map(built.grid, mask, resolution=0.25, tolerance_m=a.tolerance)
            if a.pictures:
                a.pictures.mkdir(parents=True, exist_ok=True)
                error_picture(tile.image, mask, built.grid, a.pictures / f"{held}_map.png")
        model, fixed = fold_models(a.cache, tiles, held, shipped, samples)
        row["shipped-settings"] = score_map(build_map(tile, model, MapOptions(), traversability=fixed).grid, mask,
                                            resolution=0.25, tolerance_m=a.tolerance)
        if not a.no_baselines:
            row["vineyard-2class"] = score_map(build_map(tile, model, MapOptions()).grid, mask, resolution=0.25,
                                               tolerance_m=a.tolerance)
            four = svm(a.cache, tiles, (held,), n_classes=4)
            row["svm-4class"] = score_map(build_map(tile, four, MapOptions(min_confidence=0.0)).grid, mask,
                                          resolution=0.25, tolerance_m=a.tolerance)
        for k in results:
            results[k].append(row[k])
        per_tile.append(row)
        print(f"{held}: chosen {row.get('chosen', '-')}", flush=True)
        for k in kinds:
            print(f"  {k:<16}" + " ".join("  -  " if row[k][q] is None else f"{row[k][q]:.3f}" for q in KEYS),
                  flush=True)
    pool = {k: pooled(v) for k, v in results.items()}
    print("pooled (columns: " + ", ".join(KEYS) + ")")
    for k, v in pool.items():
        print(f"  {k:<16}" + " ".join(f"{v[q]:.3f}" for q in KEYS))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"tiles": names, "tolerance_m": a.tolerance, "nested_grid": NESTED_GRID,
                                      "per_tile": per_tile, "pooled": pool}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
