"""Is an additive-chi2 SVM as accurate as the RBF SVM?  A leave-one-tile-out check on a pixel grid.

    python scripts/chi2_feasibility.py        # writes results/chi2-grid-loto.json (about 2 minutes)

For each of the four tiles held out: the shipped recipe's blocks of the other three (by-colour, 48 px,
2 classes, purity 0.75), an RBF SVC (C and gamma by inner leave-one-tile-out, as `vinemap train`)
and an exact additive-chi2 SVC (kernel sum_b 2 x_b y_b / (x_b + y_b), C by inner leave-one-tile-out),
both with balanced class weights.  Their decisions at every 8th pixel of the held-out tile (plain
path: explicit histograms), smoothed on the grid with sigma 2 grid steps (16 px) or not, labelled by
their sign (no Platt step, so the RBF figures differ from the README's), are scored on the grid's
non-void pixels and pooled over the four tiles.  An additive kernel scores as a sum over bins of
a per-bin function of the counts, the basis of a lookup-table fast path that is not built yet.
"""
import json
import sys
import time
from pathlib import Path

import cv2
import numpy as np
from sklearn.metrics.pairwise import additive_chi2_kernel
from sklearn.svm import SVC

from vinemap.descriptors import block_descriptors
from vinemap.training import block_dataset, map_labels, select_hyperparameters

sys.path.insert(0, str(Path(__file__).resolve().parent))
from loto import load_tiles  # noqa: E402

STRIDE = 8


def k_add(A, B):
    s = A.sum(1)[:, None] + B.sum(1)[None, :]
    return 0.5 * (s + additive_chi2_kernel(A, B))


def bal(pred, truth):
    return float(np.mean([np.mean(pred[truth == c] == c) for c in np.unique(truth)]))


tiles, images = load_tiles('by-colour')
X, y, groups = block_dataset(tiles, descriptor='by-colour', windows=(48,), n_classes=2, stride=16,
                             purity=0.75, max_per_class=600, seed=0)
K_all = k_add(X, X)
pooled = {(k, s): np.zeros((2, 2), int) for k in ("rbf", "chi2") for s in (0, 16)}
out = {"folds": []}
for g in np.unique(groups):
    t0 = time.time()
    tr = groups != g
    C, gamma, _ = select_hyperparameters(X[tr], y[tr], groups[tr])
    rbf = SVC(C=C, gamma=gamma, class_weight="balanced").fit(X[tr], y[tr])
    best = None
    for Cc in (0.1, 1.0, 10.0, 100.0, 1000.0):
        sc = []
        for h in np.unique(groups[tr]):
            a = tr & (groups != h); b = tr & (groups == h)
            m = SVC(C=Cc, kernel="precomputed", class_weight="balanced").fit(K_all[np.ix_(a, a)], y[a])
            sc.append(bal(m.predict(K_all[np.ix_(b, a)]), y[b]))
        if best is None or np.mean(sc) > best[1]: best = (Cc, float(np.mean(sc)))
    Xtr = X[tr]
    chi = SVC(C=best[0], kernel="precomputed", class_weight="balanced").fit(K_all[np.ix_(tr, tr)], y[tr])
    sv_chi = Xtr[chi.support_]
    t = tiles[g]
    H, W = t.mask.shape
    rr, cc = np.mgrid[STRIDE // 2:H:STRIDE, STRIDE // 2:W:STRIDE]
    centres = np.stack([rr.ravel(), cc.ravel()], 1)
    dec = {"rbf": np.empty(len(centres)), "chi2": np.empty(len(centres))}
    for i in range(0, len(centres), 4000):
        F = block_descriptors(t.bins, centres[i:i + 4000], (48,), 472)
        dec["rbf"][i:i + 4000] = rbf.decision_function(F)
        dec["chi2"][i:i + 4000] = k_add(F, sv_chi) @ chi.dual_coef_[0] + chi.intercept_[0]
    labels = map_labels(t.mask, 2)[rr, cc]
    keep = labels != 255
    fold = {"tile": t.name, "rbf": {"C": C, "gamma": gamma}, "chi2": {"C": best[0], "n_sv": int(len(sv_chi))}}
    for k in dec:
        d = dec[k].reshape(rr.shape).astype(np.float32)
        for s in (0, 16):
            ds = cv2.GaussianBlur(d, (0, 0), s / STRIDE, borderType=cv2.BORDER_REFLECT) if s else d
            pred = (ds > 0).astype(int)
            conf = np.zeros((2, 2), int)
            np.add.at(conf, (labels[keep], pred[keep]), 1)
            pooled[(k, s)] += conf
            fold[f"{k}_s{s}_acc"] = float(np.trace(conf) / conf.sum())
    out["folds"].append(fold)
    print(fold, f"({time.time() - t0:.0f}s)", flush=True)


def f1(c):
    p = c[1, 1] / max(1, c[:, 1].sum()); r = c[1, 1] / max(1, c[1].sum()); return 2 * p * r / max(1e-12, p + r)
out["pooled"] = {f"{k}_s{s}": {"accuracy": float(np.trace(c) / c.sum()), "vineyard_f1": float(f1(c)), "confusion": c.tolist()}
                 for (k, s), c in pooled.items()}
for k, v in out["pooled"].items():
    print(k, "pooled accuracy %.4f  vineyard F1 %.3f" % (v["accuracy"], v["vineyard_f1"]))
OUT = Path(__file__).resolve().parents[1] / "results" / "chi2-grid-loto.json"
OUT.write_text(json.dumps(out, indent=1) + "\n")
print("wrote", OUT)
