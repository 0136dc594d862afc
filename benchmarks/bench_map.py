"""Cost of the traversability stage (the default map), with a plain reference for its tree ensemble.

    python benchmarks/bench_map.py --json results/bench_map.json

On a 5 MP raster made by mirroring the shipped sample tile (PNOA 2020 © IGN
España / ITACyL), best of 3 after a warm-up:
1. the SVM's dense vineyard probability (the shipped 2-class model, unsmoothed);
2. the stage's features (:func:`vinemap.traversability.traversability_features`);
3. the tree ensemble on every 1 m cell: the compiled kernel against a plain
   NumPy traversal (one vectorised step per tree level), whose scores must agree,
   and against the node-by-node kernel it replaced (the same bits);
4. the edge-aware refinement (a guided filter on the obstacle probability)
   against a plain float64 version with SciPy's box means;
5. the track rule against a plain version with scikit-image's openings (the same footprints,
   float64 means; the pixels where the masks differ are counted) and the orchard rule;
6. the whole stage (:func:`vinemap.traversability.obstacle_probability`) with and without the track,
   bright-ground and orchard rules;
7. ``build_map`` whole, default (traversability) and ``--vineyard-only``.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def plain_decision(ens, X: np.ndarray) -> np.ndarray:
    """The reference: every tree walked level by level with NumPy fancy indexing, float64 compares."""
    X = np.asarray(X, np.float64)
    s = np.full(X.shape[0], ens.baseline)
    rows = np.arange(X.shape[0])
    for r in ens.roots:
        node = np.full(X.shape[0], r, np.int64)
        while True:
            f = ens.feature[node]
            inner = f >= 0
            if not inner.any():
                break
            go_left = X[rows, np.where(inner, f, 0)] <= ens.threshold[node]
            node = np.where(inner, np.where(go_left, ens.left[node], ens.right[node]), node)
        s += ens.value[node]
    return s


def plain_tracks(image, rule, resolution=0.25):
    """:func:`vinemap.tracks.track_mask` with scikit-image's openings and a float64 box mean."""
    import math

    import cv2
    from scipy.ndimage import uniform_filter
    from skimage.morphology import dilation, opening

    from vinemap.tracks import _disk, _line

    H, W = image.shape[:2]
    f = max(1, int(round(rule.cell_m / resolution)))
    h, w = -(-H // f), -(-W // f)
    img = cv2.copyMakeBorder(image, 0, h * f - H, 0, w * f - W, cv2.BORDER_REPLICATE)
    s = img.reshape(h, f, w, f, 3).astype(np.float64).mean(axis=(1, 3)) / 255
    L = s @ np.array([0.299, 0.587, 0.114])
    rm = resolution * f
    k = int(round(rule.background_m / rm)) | 1
    bright = L > uniform_filter(L, k, mode="reflect") + rule.contrast
    def binary_opening(a, fp):
        return opening(a, fp.astype(bool), mode="ignore")

    narrow = binary_opening(bright, _disk(max(1, int(round(rule.min_width / 2 / rm)))))
    wide = binary_opening(bright, _disk(max(1, int(round(rule.max_width / 2 / rm)))))
    narrow &= ~wide
    n = int(round(rule.length / rm)) | 1
    lines = np.zeros_like(narrow)
    for i in range(rule.angles):
        lines |= binary_opening(narrow, _line(n, math.pi * i / rule.angles))
    g = int(round(rule.grow / rm))
    if g:
        lines = dilation(lines, _disk(g).astype(bool), mode="ignore")
    return np.repeat(np.repeat(lines, f, 0), f, 1)[:H, :W]


def best(fn, repeats=3):
    fn()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), float(np.median(times)), out


def main() -> int:
    from bench_dense import mosaic

    from vinemap.io.image import Tile, read_tile
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map
    from vinemap.segment import segment_image
    from vinemap.traversability import load_traversability, traversability_features

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--megapixels", type=float, default=5.0)
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args()
    image = mosaic(read_tile(ROOT / "vinemap" / "data" / "sample_tile.png").image, a.megapixels)
    mp = image.shape[0] * image.shape[1] / 1e6
    model = load_model(None, n_classes=2)
    fus = load_traversability()
    res = {"megapixels": mp, "python": platform.python_version()}
    t, tm, seg = best(lambda: segment_image(image, replace(model, smooth_sigma=0.0)))
    res["svm_s_per_mp"], res["svm_s_per_mp_median"] = t / mp, tm / mp
    t, tm, X = best(lambda: traversability_features(image, seg.vineyard, cell=fus.cell))
    res["features_s_per_mp"], res["features_s_per_mp_median"] = t / mp, tm / mp
    F, h, w = X.shape
    rows = X.reshape(F, -1).T.copy()
    # as obstacle_probability scores them: the features' own (F, cells) layout, the level-by-level kernel
    t, tm, fast = best(lambda: fus.ensemble.decision_columns(X.reshape(F, -1)))
    res["ensemble_s_per_mp"], res["ensemble_cells"] = t / mp, int(rows.shape[0])
    # the node-by-node kernel it replaced (still the one for trees too deep to pad), in the same run
    from vinemap.ensemble import _ensemble_kernel

    e = fus.ensemble
    t, _, node = best(lambda: _ensemble_kernel()(rows, e.feature, e.threshold, e.left, e.right, e.value, e.roots,
                                                  float(e.baseline)))
    res["ensemble_node_by_node_s_per_mp"] = t / mp
    res["ensemble_same_bits_as_node_by_node"] = bool(np.array_equal(node, fast))
    t0 = time.perf_counter()
    ref = plain_decision(fus.ensemble, rows)
    res["ensemble_plain_s_per_mp"] = (time.perf_counter() - t0) / mp
    res["ensemble_max_abs_diff"] = float(np.abs(ref - fast).max())
    res["ensemble_ratio"] = res["ensemble_plain_s_per_mp"] / res["ensemble_s_per_mp"]
    # the edge-aware refinement: the guided filter against a plain float64 version with SciPy's box means
    from scipy.ndimage import uniform_filter

    from vinemap.traversability import guided_filter

    L = (image.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / np.float32(255)
    p = np.nan_to_num(seg.vineyard, nan=0.0).astype(np.float32)
    r, eps = fus.edge_radius or 8, fus.edge_eps
    t, tm, fast_q = best(lambda: guided_filter(L, p, r, eps))
    res["guided_filter_s_per_mp"], res["guided_filter_radius"] = t / mp, int(r)

    def plain_guided(I, q):
        I, q = I.astype(np.float64), q.astype(np.float64)

        def box(a):
            return uniform_filter(a, 2 * r + 1, mode="reflect")

        mi, mq = box(I), box(q)
        a = (box(I * q) - mi * mq) / (box(I * I) - mi * mi + eps)
        b = mq - a * mi
        return box(a) * I + box(b)

    t0 = time.perf_counter()
    ref_q = plain_guided(L, p)
    res["guided_filter_plain_s_per_mp"] = (time.perf_counter() - t0) / mp
    res["guided_filter_max_abs_diff"] = float(np.abs(ref_q - fast_q).max())
    # the track and orchard rules
    from vinemap.orchards import orchard_mask
    from vinemap.tracks import track_mask

    t, tm, trk = best(lambda: track_mask(image, fus.tracks))
    res["tracks_s_per_mp"], res["tracks_cells"] = t / mp, int(trk.sum())
    t0 = time.perf_counter()
    ref_trk = plain_tracks(image, fus.tracks)
    res["tracks_plain_s_per_mp"] = (time.perf_counter() - t0) / mp
    res["tracks_pixels_differing"] = int(np.count_nonzero(ref_trk != trk))
    t, tm, orc = best(lambda: orchard_mask(image, fus.orchard))
    res["orchards_s_per_mp"], res["orchard_cells"] = t / mp, int(orc.sum())
    # the whole stage (features, ensemble, guided filter, rules) with and without the three rules
    from vinemap.traversability import obstacle_probability

    t, tm, _ = best(lambda: obstacle_probability(image, seg.vineyard, fus))
    res["stage_s_per_mp"] = t / mp
    t, tm, _ = best(lambda: obstacle_probability(image, seg.vineyard, replace(fus, tracks=None, ground=None,
                                                                                 orchard=None)))
    res["stage_without_rules_s_per_mp"] = t / mp
    tile = Tile(image, np.ones(image.shape[:2], bool), None, None, Path("mosaic.png"))
    t, tm, _ = best(lambda: build_map(tile, model, MapOptions(), traversability=fus))
    res["build_map_default_s"], res["build_map_default_s_median"] = t, tm
    t, tm, _ = best(lambda: build_map(tile, model, MapOptions()))
    res["build_map_vineyard_only_s"], res["build_map_vineyard_only_s_median"] = t, tm
    print(f"{mp:.1f} MP, 2-class SVM ({model.svm.support_vectors.shape[0]} support vectors), "
          f"{len(fus.ensemble.roots)} trees on {rows.shape[0]} cells")
    print(f"  SVM dense vineyard probability  {res['svm_s_per_mp']:.3f} s/MP")
    print(f"  traversability features         {res['features_s_per_mp']:.3f} s/MP")
    print(f"  tree ensemble: compiled {res['ensemble_s_per_mp']:.4f} s/MP, plain {res['ensemble_plain_s_per_mp']:.3f} "
          f"s/MP ({res['ensemble_ratio']:.0f}x), max |d score| {res['ensemble_max_abs_diff']:.2e}")
    print(f"  tree ensemble, node-by-node kernel (before the level-by-level one): "
          f"{res['ensemble_node_by_node_s_per_mp']:.4f} s/MP, same bits: {res['ensemble_same_bits_as_node_by_node']}")
    print(f"  guided filter (r = {r} px): {res['guided_filter_s_per_mp']:.4f} s/MP, plain float64 "
          f"{res['guided_filter_plain_s_per_mp']:.3f} s/MP, max |d| {res['guided_filter_max_abs_diff']:.1e}")
    print(f"  track rule: {res['tracks_s_per_mp']:.4f} s/MP, plain (scikit-image openings) "
          f"{res['tracks_plain_s_per_mp']:.3f} s/MP, {res['tracks_pixels_differing']} of {res['tracks_cells']} "
          "track pixels differ")
    print(f"  orchard rule: {res['orchards_s_per_mp']:.4f} s/MP ({res['orchard_cells']} orchard pixels)")
    print(f"  the whole stage: {res['stage_s_per_mp']:.3f} s/MP, without the three rules "
          f"{res['stage_without_rules_s_per_mp']:.3f} s/MP")
    print(f"  build_map: default {res['build_map_default_s']:.2f} s, --vineyard-only "
          f"{res['build_map_vineyard_only_s']:.2f} s (best of 3)")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
