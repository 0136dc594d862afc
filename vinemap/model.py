"""The segmentation model: descriptor settings + a fitted RBF SVM as arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["SegmentationModel", "SVMArrays", "sigmoid_probabilities", "CLASS_SETS"]

@dataclass(frozen=True)
class SVMArrays:
    """A fitted one-vs-rest RBF SVM as plain arrays.

    Attributes
    ----------
    support_vectors : (S, D) float64
    dual_coef : (B, S) float64
        One row per binary problem (B = 1 for two classes, else n_classes).
    intercept : (B,) float64
    sigmoid : (B, 2) float64
        Platt ``(A, B)`` per binary problem.
    gamma : float
        RBF ``exp(-gamma ||x - s||^2)``.
    n_classes : int
    """

    support_vectors: np.ndarray
    dual_coef: np.ndarray
    intercept: np.ndarray
    sigmoid: np.ndarray
    gamma: float
    n_classes: int

    def decision_function(self, X: np.ndarray) -> np.ndarray:
        """Plain evaluation: ``(n, B)`` decision values (reference implementation)."""
        X = np.asarray(X, np.float64)
        sv = self.support_vectors
        d2 = (X * X).sum(1)[:, None] - 2.0 * X @ sv.T + (sv * sv).sum(1)[None, :]
        np.maximum(d2, 0.0, out=d2)
        return np.exp(-self.gamma * d2) @ self.dual_coef.T + self.intercept

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        return sigmoid_probabilities(self.decision_function(X), self.sigmoid, self.n_classes)


def sigmoid_probabilities(decision: np.ndarray, sigmoid: np.ndarray, n_classes: int, *,
                          axis: int = -1) -> np.ndarray:
    """Class probabilities from one-vs-rest decision values along ``axis`` (the problems).

    Two classes: ``[1 - p, p]`` with ``p`` the positive class's sigmoid.  More:
    each class's sigmoid divided by their sum (uniform where all are 0).
    """
    decision = np.moveaxis(np.asarray(decision), axis, 0)
    shape = (-1,) + (1,) * (decision.ndim - 1)
    A = sigmoid[:, 0].astype(decision.dtype).reshape(shape)
    B = sigmoid[:, 1].astype(decision.dtype).reshape(shape)
    z = A * decision
    z += B
    z *= -0.5
    np.tanh(z, out=z)
    z += 1.0
    z *= 0.5  # p = 1 / (1 + exp(A f + B)), the logistic function without overflow
    if n_classes == 2:
        out = np.concatenate([1.0 - z, z], axis=0)
    else:
        total = z.sum(axis=0, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out = np.where(total > 0, z / np.where(total > 0, total, 1), 1.0 / n_classes)
    return np.moveaxis(out, 0, axis)


#: class names by index; indices equal the label values of the masks (0 other,
#: 1 vineyard, 2 trees, 3 road).  A 2-class model folds trees and road into other.
CLASS_SETS = {
    2: ("other", "vineyard"),
    4: ("other", "vineyard", "trees", "road"),
}


@dataclass(frozen=True)
class SegmentationModel:
    """Everything dense segmentation needs.

    Attributes
    ----------
    descriptor : {'by-colour', 'plus-colour'}
    windows : tuple of int
        Window sizes in pixels (at ``gsd``); the descriptor concatenates one
        histogram per window.
    classes : tuple of str
        Class names; index = mask label value.
    gsd : float
        Ground sampling distance the model was trained at (m/px).
    svm : SVMArrays
    smooth_sigma : float
        Gaussian smoothing (pixels) of the decision maps before calibration;
        0 disables it.
    info : dict
        JSON-able provenance: hyperparameters, training data, versions.
    photometric : (1, 3) tuple of float or None
        Reference 90th percentile of ``log v`` per band
        (:mod:`vinemap.photometric`): every raster is normalised onto them
        before it is segmented.  None: rasters are read as they are.
    """

    descriptor: str
    windows: tuple[int, ...]
    classes: tuple[str, ...]
    gsd: float
    svm: SVMArrays
    smooth_sigma: float = 0.0
    info: dict = field(default_factory=dict)
    photometric: tuple | None = None

    def __post_init__(self):
        from .descriptors import get_descriptor  # (imports the compiled kernels: not needed to load the CLI)

        d = get_descriptor(self.descriptor)
        if not self.windows or any(int(w) < 3 for w in self.windows):
            raise ValueError(f"windows == {self.windows}, each must be >= 3 pixels")
        if self.classes not in CLASS_SETS.values():
            raise ValueError(f"classes == {self.classes}, must be one of {list(CLASS_SETS.values())}")
        n_feat = d.n_bins * len(self.windows)
        if self.svm.support_vectors.ndim != 2 or self.svm.support_vectors.shape[1] != n_feat:
            raise ValueError(
                f"support vectors have shape {self.svm.support_vectors.shape}, expected (S, {n_feat}) "
                f"for descriptor {self.descriptor!r} with windows {self.windows}"
            )
        n_prob = 1 if len(self.classes) == 2 else len(self.classes)
        S = self.svm.support_vectors.shape[0]
        if self.svm.dual_coef.shape != (n_prob, S) or self.svm.intercept.shape != (n_prob,) \
                or self.svm.sigmoid.shape != (n_prob, 2):
            raise ValueError("dual_coef / intercept / sigmoid shapes do not match the classes")
        if self.svm.n_classes != len(self.classes):
            raise ValueError("svm.n_classes does not match classes")
        if not (self.gsd > 0 and np.isfinite(self.gsd)):
            raise ValueError(f"gsd == {self.gsd}, must be > 0")
        if not (self.svm.gamma > 0):
            raise ValueError(f"gamma == {self.svm.gamma}, must be > 0")
        if not (np.isfinite(self.smooth_sigma) and 0 <= self.smooth_sigma <= 64):
            raise ValueError(f"smooth_sigma == {self.smooth_sigma}, must be in 0..64 px")
        if self.photometric is not None:
            from .photometric import check_reference

            ref = check_reference(self.photometric)
            object.__setattr__(self, "photometric", tuple(tuple(float(v) for v in row) for row in ref))

    @property
    def n_bins(self) -> int:
        from .descriptors import get_descriptor

        return get_descriptor(self.descriptor).n_bins
