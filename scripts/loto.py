"""Leave-one-tile-out evaluation of the training recipe on the real PNOA tiles.

For every configuration and every tile: train on the other tiles (C and gamma
chosen by leave-one-tile-out inside those), segment the held-out tile densely
and score every non-void pixel.  The pooled confusion over the four held-out
tiles gives the tables in the README.

    python scripts/loto.py --out results/loto.json            # the README's configurations
    python scripts/loto.py --descriptor by-colour --classes 2 --windows 48 --smooth 0 8
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from vinemap.descriptors import pixel_bins
from vinemap.evaluate import score_labels
from vinemap.io.image import read_mask, read_tile
from vinemap.segment import decision_maps, probabilities_from_decisions
from vinemap.training import TrainingTile, train_model

THRESHOLDS = (0.3, 0.4, 0.5)
DATA = Path(os.environ.get("VINEMAP_DATA", Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "pnoa"))


def load_tiles(descriptor):
    tiles, images = [], {}
    for png in sorted((DATA / "train").glob("*_mask.png")):
        name = png.name[: -len("_mask.png")]
        tile = read_tile(DATA / "train" / f"{name}.png")
        mask = read_mask(png, tile.image.shape[:2])
        tiles.append(TrainingTile(name, pixel_bins(tile.image, descriptor), mask))
        images[name] = tile.image
    return tiles, images


def _normalised(tiles, images, names, descriptor):
    """The tiles' bins and images normalised onto the light of the tiles ``names`` (vinemap.photometric),
    and that reference."""
    from vinemap.photometric import band_log_quantiles, normalise_image, reference_of

    ref = reference_of([band_log_quantiles((images[n], None)) for n in names])
    imgs = {t.name: normalise_image(images[t.name], None, ref) for t in tiles}
    return [replace(t, bins=pixel_bins(imgs[t.name], descriptor)) for t in tiles], imgs, ref


def run_config(descriptor, n_classes, windows, smooths, stride, max_per_class, purity, photometric=False):
    tiles0, images0 = load_tiles(descriptor)
    per_smooth = {s: [] for s in smooths}
    folds = []
    for i in range(len(tiles0)):
        tiles, images, ref = tiles0, images0, None
        if photometric:  # the held-out tile normalised onto the training tiles' light, as a model does it
            tiles, images, ref = _normalised(tiles0, images0, [t.name for j, t in enumerate(tiles0) if j != i],
                                             descriptor)
        held = tiles[i]
        t0 = time.time()
        train = [t for j, t in enumerate(tiles) if j != i]
        model, report = train_model(train, descriptor=descriptor, n_classes=n_classes, windows=windows,
                                    stride=stride, max_per_class=max_per_class, purity=purity, photometric=ref)
        t1 = time.time()
        dec = decision_maps(images[held.name], model, bins=held.bins)
        t2 = time.time()
        for s in smooths:
            prob = probabilities_from_decisions(dec, replace(model, smooth_sigma=float(s)))
            pred = prob.argmax(0).astype(np.uint8)
            per_smooth[s].append(score_labels(held.mask, pred, model.classes))
            if n_classes == 2:
                for t in THRESHOLDS:
                    pt = (prob[1] >= t).astype(np.uint8)
                    per_smooth.setdefault((s, t), []).append(score_labels(held.mask, pt, model.classes))
        folds.append({"held_out": held.name, "C": model.info["hyperparameters"]["C"],
                      "gamma": model.info["hyperparameters"]["gamma"], "n_sv": int(model.svm.support_vectors.shape[0]),
                      "train_s": round(t1 - t0, 1), "segment_s": round(t2 - t1, 1),
                      "block_test_accuracy": report["test_accuracy"]})
        print(f"  fold {held.name}: C={folds[-1]['C']} gamma={folds[-1]['gamma']:.3g} nSV={folds[-1]['n_sv']} "
              f"train {t1 - t0:.0f}s segment {t2 - t1:.1f}s "
              + " ".join(f"s{s}:acc={per_smooth[s][-1]['accuracy']:.3f},F1={per_smooth[s][-1]['vineyard']['f1']:.3f}"
                         for s in smooths), flush=True)
    out = []
    for s in list(per_smooth):
        C = sum(np.array(r["confusion"]["matrix"]) for r in per_smooth[s])
        labels = per_smooth[s][0]["confusion"]["labels"]
        # pooled score from the summed confusion matrix
        n = len(labels)
        truth = np.repeat(np.arange(n), C.sum(1))
        pred = np.concatenate([np.repeat(np.arange(n), C[i]) for i in range(n)])
        pooled = score_labels(truth.astype(np.uint8), pred.astype(np.uint8), tuple(labels))
        out.append({"descriptor": descriptor, "classes": n_classes, "windows": list(windows), "smooth_sigma": s, "stride": stride, "max_per_class": max_per_class, "purity": purity, "photometric": photometric,
                    "pooled": pooled, "per_tile": dict(zip([f["held_out"] for f in folds], per_smooth[s])),
                    "folds": folds})
        print(f"{descriptor} {n_classes}cl win={windows} smooth/thr={s} stride={stride} max={max_per_class} purity={purity}: pooled acc={pooled['accuracy']:.3f} "
              f"vineyard F1={pooled['vineyard']['f1']:.3f} P={pooled['vineyard']['precision']:.3f} "
              f"R={pooled['vineyard']['recall']:.3f}", flush=True)
    return out


def main():
    warnings.filterwarnings("ignore", message="y_pred contains classes not in y_true")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--descriptor", nargs="+", default=["by-colour"])
    ap.add_argument("--classes", type=int, nargs="+", default=[2])
    ap.add_argument("--windows", nargs="+", default=["48"], help="comma-separated window sets, e.g. 48 32,64")
    ap.add_argument("--smooth", type=float, nargs="+", default=[0.0, 8.0])
    ap.add_argument("--stride", type=int, default=16)
    ap.add_argument("--max-per-class", type=int, default=600)
    ap.add_argument("--purity", type=float, default=0.9)
    ap.add_argument("--photometric", action="store_true",
                    help="normalise every tile onto the training tiles' light, as the shipped models do")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args()
    results = []
    for d in a.descriptor:
        for k in a.classes:
            for w in a.windows:
                wins = tuple(int(x) for x in w.split(","))
                results += run_config(d, k, wins, a.smooth, a.stride, a.max_per_class, a.purity, a.photometric)
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
