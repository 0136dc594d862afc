"""Pixel-level scoring against a label mask (the paper's Tables 2 and 4)."""

from __future__ import annotations

import numpy as np

__all__ = ["VOID", "STRUCTURE", "confusion_matrix", "score_labels", "score_map", "boundary_f"]

VOID = 255
#: mask label of structures (buildings, roofs, sheds, walls, pools and other water, parked machinery);
#: no SVM has this class (structures were painted "other" before the label existed), so pixel scores
#: count it as other, and the map scores it as an obstacle
STRUCTURE = 4


def confusion_matrix(truth: np.ndarray, predicted: np.ndarray, n_classes: int) -> np.ndarray:
    """``C[i, j]`` = pixels of true class ``i`` predicted as ``j``; void (255) skipped.

    Examples
    --------
    >>> confusion_matrix(np.array([0, 1, 1, 255]), np.array([0, 1, 0, 1]), 2)
    array([[1, 0],
           [1, 1]])
    """
    t = np.asarray(truth).ravel()
    p = np.asarray(predicted).ravel()
    keep = (t != VOID) & (p != VOID)
    t, p = t[keep].astype(np.int64), p[keep].astype(np.int64)
    if t.size and (t.max() >= n_classes or p.max() >= n_classes):
        raise ValueError(f"labels must be < {n_classes} (or 255 for void)")
    return np.bincount(t * n_classes + p, minlength=n_classes * n_classes).reshape(n_classes, n_classes)


def _ratio(a: float, b: float) -> float:
    return float(a / b) if b else 0.0


def _binary(tp, fp, fn, tn=None):
    prec, rec = _ratio(tp, tp + fp), _ratio(tp, tp + fn)
    out = {"tp": int(tp), "fp": int(fp), "fn": int(fn)}
    if tn is not None:
        out["tn"] = int(tn)
        out["accuracy"] = _ratio(tp + tn, tp + fp + fn + tn)
    out.update(precision=prec, recall=rec, f1=_ratio(2 * prec * rec, prec + rec))
    return out


def score_labels(truth: np.ndarray, predicted: np.ndarray, classes: tuple[str, ...]) -> dict:
    """Score a predicted label map against the mask.

    Parameters
    ----------
    truth : (M, N) uint8
        Mask labels (0 other, 1 vineyard, 2 trees, 3 road, 4 structure, 255
        void).  For a 2-class model, trees, road and structure count as
        "other"; for a 4-class model, structure counts as "other" (the SVM's
        training labels had no structure class).
    predicted : (M, N) uint8
        Predicted class indices (255 = not classified, skipped).
    classes : tuple of str
        The model's class names (index = label value).

    Returns
    -------
    dict
        ``pixels``, ``accuracy``, ``vineyard`` (2-class view: vineyard vs rest,
        with ``accuracy``, ``precision``, ``recall``, ``f1``, ``tp``, ``fp``,
        ``fn``, ``tn``), ``classes`` (per class ``tp``, ``fp``, ``fn``,
        ``precision`` = TP/(TP+FP), the paper's per-class "accuracy",
        ``recall``, ``f1``) and ``confusion`` (``labels``, ``matrix``: rows
        true, columns predicted).  Fractions lie in [0, 1].
    """
    truth = np.asarray(truth)
    predicted = np.asarray(predicted)
    if truth.shape != predicted.shape:
        raise ValueError(f"mask shape {truth.shape} differs from prediction shape {predicted.shape}")
    n = len(classes)
    t = truth.astype(np.int64)
    if n == 2:
        t = np.where((t != VOID) & (t != 1), 0, t)
    else:
        t = np.where(t == STRUCTURE, 0, t)
    C = confusion_matrix(t, predicted, n)
    total = int(C.sum())
    per_class = {}
    for i, name in enumerate(classes):
        tp = C[i, i]
        per_class[name] = _binary(tp, C[:, i].sum() - tp, C[i, :].sum() - tp)
    v = classes.index("vineyard")
    tp = C[v, v]
    fp = C[:, v].sum() - tp
    fn = C[v, :].sum() - tp
    return {
        "pixels": total,
        "accuracy": _ratio(np.trace(C), total),
        "vineyard": _binary(tp, fp, fn, total - tp - fp - fn),
        "classes": per_class,
        "confusion": {"labels": list(classes), "matrix": C.tolist()},
    }


#: mask labels a ground robot must not drive into, and those it may drive on
OBSTACLE_LABELS = (1, 2, STRUCTURE)  # vineyard, trees, structures


def _edges(binary: np.ndarray, labelled: np.ndarray) -> np.ndarray:
    """Pixels of ``binary`` with a 4-neighbour on the other side, both labelled."""
    e = np.zeros(binary.shape, bool)
    for a, b in (((slice(None, -1), slice(None)), (slice(1, None), slice(None))),
                 ((slice(None), slice(None, -1)), (slice(None), slice(1, None)))):
        d = (binary[a] != binary[b]) & labelled[a] & labelled[b]
        e[a] |= d
        e[b] |= d
    return e


def boundary_f(truth_obstacle: np.ndarray, predicted_obstacle: np.ndarray, labelled: np.ndarray,
               tolerance_px: float) -> dict:
    """Boundary precision, recall and F-score with a distance tolerance.

    An edge pixel is one whose 4-neighbour lies on the other side, both
    pixels labelled (void and no-data make no edges).  Precision is the share
    of predicted edge pixels within ``tolerance_px`` of a true edge pixel,
    recall the share of true edge pixels within ``tolerance_px`` of a
    predicted one.

    Examples
    --------
    >>> t = np.zeros((20, 20), bool); t[:, 10:] = True
    >>> p = np.zeros((20, 20), bool); p[:, 12:] = True
    >>> lab = np.ones((20, 20), bool)
    >>> boundary_f(t, p, lab, 2)["f"], boundary_f(t, p, lab, 1)["f"]
    (1.0, 0.5)
    """
    import cv2

    te = _edges(np.asarray(truth_obstacle, bool), labelled)
    pe = _edges(np.asarray(predicted_obstacle, bool), labelled)
    nt, npred = int(te.sum()), int(pe.sum())
    if nt == 0 or npred == 0:
        return {"precision": float(nt == 0 and npred == 0), "recall": float(nt == 0), "f": float(nt == npred == 0),
                "true_edge_px": nt, "predicted_edge_px": npred}
    # distance (px) to the nearest edge pixel of the other map
    dt = cv2.distanceTransform((~te).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    dp = cv2.distanceTransform((~pe).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    prec = float(np.count_nonzero(dt[pe] <= tolerance_px) / npred)
    rec = float(np.count_nonzero(dp[te] <= tolerance_px) / nt)
    return {"precision": prec, "recall": rec, "f": _ratio(2 * prec * rec, prec + rec),
            "true_edge_px": nt, "predicted_edge_px": npred}


def score_map(grid: np.ndarray, truth: np.ndarray, *, resolution: float, tolerance_m: float = 2.0,
              obstacle_labels: tuple[int, ...] = OBSTACLE_LABELS) -> dict:
    """Score an occupancy grid (image order, same size as the mask) as a robot drives it.

    Shares of labelled cells that the map gets right, unknown counted as
    wrong: ``vineyard_occupied`` (mask 1), ``trees_occupied`` (2),
    ``structure_occupied`` (4), ``roads_free`` (3), ``other_free`` (0)
    (None where the mask has no cell of that label); ``boundary_f`` (with
    ``boundary_precision``, ``boundary_recall``): occupied cells' edges
    against the edges of the mask's obstacle labels (``obstacle_labels``:
    vineyard, trees and structures), within ``tolerance_m``;
    ``boundary_f_vineyard``: the same against vineyard edges alone, the
    edges of occupied cells labelled trees or structure left out.
    ``cells`` counts the labelled cells per label.

    Examples
    --------
    >>> truth = np.array([[1, 1, 0, 3, 4], [2, 2, 0, 255, 4]], np.uint8)
    >>> grid = np.array([[100, -1, 0, 0, 0], [100, 0, 100, 100, 100]], np.int8)
    >>> s = score_map(grid, truth, resolution=1.0)
    >>> s["vineyard_occupied"], s["trees_occupied"], s["structure_occupied"], s["roads_free"], s["other_free"]
    (0.5, 0.5, 0.5, 1.0, 0.5)
    """
    grid = np.asarray(grid)
    truth = np.asarray(truth)
    if grid.shape != truth.shape:
        raise ValueError(f"mask shape {truth.shape} differs from the map's {grid.shape}")
    occ, free = grid == 100, grid == 0
    out = {}
    cells = {}
    for key, label, want in (("vineyard_occupied", 1, occ), ("trees_occupied", 2, occ),
                             ("structure_occupied", STRUCTURE, occ), ("roads_free", 3, free),
                             ("other_free", 0, free)):
        m = truth == label
        n = int(m.sum())
        cells[key.split("_")[0]] = n
        out[key] = float(np.count_nonzero(want & m) / n) if n else None
    labelled = truth != VOID
    tol = float(tolerance_m) / float(resolution)
    b = boundary_f(np.isin(truth, obstacle_labels), occ, labelled, tol)
    out.update(boundary_f=b["f"], boundary_precision=b["precision"], boundary_recall=b["recall"],
               true_edge_px=b["true_edge_px"], predicted_edge_px=b["predicted_edge_px"])
    # vineyard edges alone: occupied edges within trees or structures are not counted against the map
    other_obstacle = np.isin(truth, (2, STRUCTURE))
    vb = boundary_f(truth == 1, occ & ~other_obstacle, labelled & ~other_obstacle, tol)
    out["boundary_f_vineyard"] = vb["f"]
    out["tolerance_m"] = float(tolerance_m)
    out["cells"] = cells
    return out
