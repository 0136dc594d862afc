"""Training data (image blocks) and training of a :class:`SegmentationModel`.

Blocks are the paper's "sub-images": square windows of the largest
descriptor window, centred on a regular grid of pixels (``stride``).  A block
takes a class when at least ``purity`` of its labelled pixels have that class
(roads, narrower than a window, need only ``THIN_CLASS_PURITY``)
and at most ``max_void`` of it is void (255); other blocks are skipped.  Each
class is capped at ``max_per_class`` blocks per tile (random, seeded), so no
tile or class dominates.

Hyperparameters ``C`` and ``gamma`` are chosen by *leave-one-tile-out*
cross-validation on the blocks (blocks of one tile are not independent, so a
random split would flatter every setting), scoring balanced block accuracy.
``gamma`` candidates are multiples of ``1 / median squared distance``.
"""

from __future__ import annotations

import platform
from dataclasses import dataclass

import numpy as np
from sklearn.model_selection import train_test_split
from sklearn.svm import SVC

from .classifier import VineyardClassifier
from .descriptors import block_descriptors, get_descriptor
from .evaluate import STRUCTURE, VOID
from .model import CLASS_SETS, SegmentationModel

__all__ = ["TrainingTile", "map_labels", "sample_blocks", "block_dataset", "train_model"]


@dataclass(frozen=True)
class TrainingTile:
    name: str
    bins: np.ndarray  # (n_maps, M, N) from pixel_bins
    mask: np.ndarray  # (M, N) uint8 labels


def map_labels(mask: np.ndarray, n_classes: int) -> np.ndarray:
    """Mask labels -> class indices: for 2 classes trees, road and structure become other (0); for 4
    classes structure (label 4) becomes other, as it was painted before it had a label of its own."""
    mask = np.asarray(mask)
    if n_classes == 4:
        return np.where(mask == STRUCTURE, 0, mask).astype(np.uint8)
    out = np.where(mask == 1, 1, 0).astype(np.uint8)
    out[mask == VOID] = VOID
    return out


def _box_counts(indicator: np.ndarray, rows: np.ndarray, cols: np.ndarray, win: int) -> np.ndarray:
    ii = np.zeros((indicator.shape[0] + 1, indicator.shape[1] + 1), np.int64)
    ii[1:, 1:] = indicator.cumsum(0).cumsum(1)
    lo = win // 2
    r0, c0 = rows - lo, cols - lo
    r1, c1 = r0 + win, c0 + win
    return ii[r1, c1] - ii[r0, c1] - ii[r1, c0] + ii[r0, c0]


#: thin linear classes (roads, 6-8 m wide) never fill a 48 px (12 m) window: a
#: block takes such a class when this share of its labelled pixels has it
THIN_CLASS_PURITY = {"road": 0.35}


def sample_blocks(labels: np.ndarray, window: int, *, stride: int, n_classes: int, purity: float = 0.75,
                  class_purity: dict[int, float] | None = None,
                  max_void: float = 0.25, max_per_class: int | None = None,
                  rng: np.random.Generator | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Centres and classes of the pure blocks of one tile.

    Parameters
    ----------
    labels : (M, N) uint8
        Class indices (:func:`map_labels`), 255 void.
    window : int
        Block size (pixels); blocks lie fully inside the tile.
    stride : int
        Spacing of block centres.
    n_classes : int
    purity, max_void : float
    class_purity : dict, optional
        Per-class purity overriding ``purity`` (class index -> share); a
        class listed here wins over the others when both qualify.
    max_per_class : int, optional
    rng : numpy Generator

    Returns
    -------
    centres : (K, 2) int64 (row, col)
    classes : (K,) int64
    """
    H, W = labels.shape
    lo = window // 2
    rs = np.arange(lo, H - (window - lo) + 1, stride)
    cs = np.arange(lo, W - (window - lo) + 1, stride)
    if rs.size == 0 or cs.size == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    rr, cc = (a.ravel() for a in np.meshgrid(rs, cs, indexing="ij"))
    area = window * window
    void = _box_counts(labels == VOID, rr, cc, window)
    counts = np.stack([_box_counts(labels == k, rr, cc, window) for k in range(n_classes)], axis=1)
    labelled = area - void
    share = counts / np.maximum(labelled, 1)[:, None]
    need = np.full(n_classes, purity)
    for k, v in (class_purity or {}).items():
        need[k] = v
    ok = share >= need[None, :]
    # priority: thin classes (own purity) first, then the majority class
    order = np.argsort([0 if k in (class_purity or {}) else 1 for k in range(n_classes)], kind="stable")
    best = np.full(len(rr), -1)
    for k in order[::-1]:
        best[ok[:, k]] = k
    keep = (void <= max_void * area) & (labelled > 0) & (best >= 0)
    centres = np.stack([rr[keep], cc[keep]], axis=1)
    classes = best[keep]
    if max_per_class is not None:
        rng = rng or np.random.default_rng(0)
        sel = []
        for k in range(n_classes):
            idx = np.flatnonzero(classes == k)
            if idx.size > max_per_class:
                idx = np.sort(rng.choice(idx, max_per_class, replace=False))
            sel.append(idx)
        sel = np.sort(np.concatenate(sel))
        centres, classes = centres[sel], classes[sel]
    return centres, classes


def block_dataset(tiles: list[TrainingTile], *, descriptor: str, windows: tuple[int, ...], n_classes: int,
                  stride: int, purity: float = 0.75, max_per_class: int | None = 600, seed: int = 0):
    """Descriptors ``X``, classes ``y`` and tile index ``groups`` of all blocks."""
    d = get_descriptor(descriptor)
    rng = np.random.default_rng(seed)
    Xs, ys, gs = [], [], []
    for g, t in enumerate(tiles):
        labels = map_labels(t.mask, n_classes)
        class_purity = {CLASS_SETS[n_classes].index(n): v for n, v in THIN_CLASS_PURITY.items()
                        if n in CLASS_SETS[n_classes]}
        centres, cls = sample_blocks(labels, max(windows), stride=stride, n_classes=n_classes, purity=purity,
                                     class_purity=class_purity,
                                     max_per_class=max_per_class, rng=rng)
        Xs.append(block_descriptors(t.bins, centres, windows, d.n_bins))
        ys.append(cls)
        gs.append(np.full(len(cls), g))
    return np.concatenate(Xs), np.concatenate(ys), np.concatenate(gs)


def median_sq_distance(X: np.ndarray, rng: np.random.Generator | None = None, n: int = 500) -> float:
    rng = rng or np.random.default_rng(0)
    idx = rng.choice(len(X), min(n, len(X)), replace=False)
    A = X[idx]
    d2 = (A * A).sum(1)[:, None] - 2 * A @ A.T + (A * A).sum(1)[None, :]
    return float(np.median(d2[np.triu_indices(len(A), 1)]))


def select_hyperparameters(X, y, groups, *, Cs=(1.0, 10.0, 100.0, 1000.0),
                           gamma_factors=(1 / 8, 1 / 4, 1 / 2, 1.0, 2.0)):
    """Leave-one-tile-out grid search; returns (C, gamma, table of scores)."""
    med = median_sq_distance(X)
    table = []
    tiles = np.unique(groups)
    for C in Cs:
        for gf in gamma_factors:
            gamma = gf / med
            scores = []
            for g in tiles:
                tr, te = groups != g, groups == g
                if len(np.unique(y[tr])) < 2 or te.sum() == 0:
                    continue
                clf = SVC(C=C, gamma=gamma, class_weight="balanced", cache_size=500).fit(X[tr], y[tr])
                pred, truth = clf.predict(X[te]), y[te]
                # balanced accuracy over the classes present in the held-out tile
                scores.append(float(np.mean([np.mean(pred[truth == c] == c) for c in np.unique(truth)])))
            table.append({"C": C, "gamma": gamma, "gamma_factor": gf, "loto_balanced_accuracy": float(np.mean(scores))})
    best = max(table, key=lambda r: r["loto_balanced_accuracy"])
    return best["C"], best["gamma"], table


def train_model(tiles: list[TrainingTile], *, descriptor: str = "by-colour", n_classes: int = 2,
                windows: tuple[int, ...] = (48,), gsd: float = 0.25, stride: int = 16, purity: float = 0.75,
                max_per_class: int | None = 600, C: float | None = None, gamma: float | None = None,
                smooth_sigma: float = 0.0, test_size: float = 0.15, seed: int = 0,
                tile_names: list[str] | None = None, photometric=None) -> tuple[SegmentationModel, dict]:
    """Sample blocks, choose C/gamma by leave-one-tile-out, fit, and report.

    ``photometric`` (the reference percentile, :func:`vinemap.photometric.reference_of`) is stored in the
    model: the tiles' descriptors must then have been computed on images normalised onto it
    (:func:`vinemap.photometric.normalise_image`), as every raster is when the model segments it.

    Returns
    -------
    model : SegmentationModel
        Trained on the training split of the blocks.
    report : dict
        Blocks per class, train/test counts, block confusion matrix and
        accuracy on the held-out blocks (the paper's Tables 1 and 3), and the
        cross-validation table.
    """
    classes = CLASS_SETS[n_classes]
    X, y, groups = block_dataset(tiles, descriptor=descriptor, windows=windows, n_classes=n_classes,
                                 stride=stride, purity=purity, max_per_class=max_per_class, seed=seed)
    missing = [classes[k] for k in range(len(classes)) if not np.any(y == k)]
    if missing:
        raise ValueError(f"no training blocks of class {', '.join(map(repr, missing))}: add tiles that show it, "
                         f"or lower --purity / the window size")
    cv_table = []
    if C is None or gamma is None:
        if len(np.unique(groups)) >= 2:
            C_sel, gamma_sel, cv_table = select_hyperparameters(X, y, groups)
        else:
            C_sel, gamma_sel = 10.0, 1.0 / median_sq_distance(X)
        C = C_sel if C is None else C
        gamma = gamma_sel if gamma is None else gamma
    idx = np.arange(len(y))
    tr, te = train_test_split(idx, test_size=test_size, stratify=y, random_state=seed)
    clf = VineyardClassifier(C=C, gamma=gamma).fit(X[tr], y[tr], groups=groups[tr])
    pred = clf.predict(X[te])
    K = len(classes)
    conf = np.zeros((K, K), int)
    np.add.at(conf, (y[te], pred), 1)
    names = tile_names or [t.name for t in tiles]
    report = {
        "blocks": {
            name: {"total": int((y == k).sum()), "train": int((y[tr] == k).sum()), "test": int((y[te] == k).sum())}
            for k, name in enumerate(classes)
        },
        "test_confusion": {"labels": list(classes), "matrix": conf.tolist()},
        "test_accuracy": float(np.trace(conf) / max(1, conf.sum())),
        "cv": cv_table,
    }
    import scipy
    import skimage
    import sklearn

    info = {
        "hyperparameters": {"C": float(C), "gamma": float(gamma), "selected_by": "leave-one-tile-out" if cv_table else "given"},
        "training": {"tiles": names, "stride": stride, "purity": purity, "max_per_class": max_per_class,
                     "seed": seed, "n_blocks": int(len(y)), "n_train": int(len(tr))},
        "versions": {"numpy": np.__version__, "scikit-learn": sklearn.__version__,
                     "scikit-image": skimage.__version__, "scipy": scipy.__version__,
                     "python": platform.python_version()},
        "report": report,
    }
    model = SegmentationModel(descriptor, tuple(int(w) for w in windows), classes, float(gsd), clf.to_arrays(),
                              float(smooth_sigma), info, photometric)
    return model, report
