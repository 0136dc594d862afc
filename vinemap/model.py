"""The segmentation model: descriptor settings + a fitted RBF SVM as arrays."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .classifier import SVMArrays
from .descriptors import get_descriptor

__all__ = ["SegmentationModel", "CLASS_SETS"]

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
    """

    descriptor: str
    windows: tuple[int, ...]
    classes: tuple[str, ...]
    gsd: float
    svm: SVMArrays
    smooth_sigma: float = 0.0
    info: dict = field(default_factory=dict)

    def __post_init__(self):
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

    @property
    def n_bins(self) -> int:
        return get_descriptor(self.descriptor).n_bins

    @property
    def halo(self) -> int:
        """Rows of context a strip needs on each side (half the largest window)."""
        return max(self.windows) // 2 + 1
