"""Pixel-level scoring against a label mask (the paper's Tables 2 and 4)."""

from __future__ import annotations

import numpy as np

__all__ = ["VOID", "confusion_matrix", "score_labels"]

VOID = 255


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
        Mask labels (0 other, 1 vineyard, 2 trees, 3 road, 255 void).  For a
        2-class model, trees and road count as "other".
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
