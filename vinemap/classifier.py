"""RBF support vector classifier (one-vs-rest) with sigmoid-calibrated probabilities.

:class:`VineyardClassifier` is a scikit-learn estimator.  Each class (or, for
two classes, the positive class only) gets a binary RBF :class:`~sklearn.svm.SVC`
(libsvm); its decision value ``f`` is turned into a probability by Platt's
sigmoid ``p = 1 / (1 + exp(A f + B))`` fitted on *out-of-fold* decision values
(``groups``: folds never split a tile), then the one-vs-rest probabilities are
normalised to sum to one, as :class:`sklearn.calibration.CalibratedClassifierCV`
does.  ``SVC(probability=True)`` is not used (deprecated in scikit-learn 1.9).

A fitted classifier reduces to plain arrays (:class:`SVMArrays`): the union of
support vectors, one row of dual coefficients per binary problem, intercepts
and sigmoid parameters.  Those arrays are what a model file stores and what the
dense fast path evaluates.
"""

from __future__ import annotations

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.linear_model import LogisticRegression
from sklearn.model_selection import GroupKFold, StratifiedKFold
from sklearn.svm import SVC
from sklearn.utils.multiclass import check_classification_targets
from sklearn.utils.validation import check_is_fitted, validate_data

from .model import SVMArrays, sigmoid_probabilities

__all__ = ["SVMArrays", "VineyardClassifier", "sigmoid_probabilities"]


class VineyardClassifier(ClassifierMixin, BaseEstimator):
    """One-vs-rest RBF SVM with out-of-fold Platt calibration.

    Parameters
    ----------
    C : float, default=10.0
        SVM regularisation.
    gamma : float, default=1.0
        RBF kernel width.
    cv : int, default=4
        Folds for the out-of-fold calibration decisions (group folds when
        ``groups`` is given to :meth:`fit`, stratified folds otherwise).
    class_weight : {'balanced', None} or dict, default='balanced'
        'balanced' weighs each binary problem's two sides equally; a dict
        maps class labels to sample weights.
    random_state : int, default=0

    Attributes
    ----------
    classes_ : (n_classes,) array
    svms_ : list of SVC
        One per binary problem.
    sigmoid_ : (B, 2) array
    """

    def __init__(self, C=10.0, gamma=1.0, cv=4, class_weight="balanced", random_state=0):
        self.C = C
        self.gamma = gamma
        self.cv = cv
        self.class_weight = class_weight
        self.random_state = random_state

    def _svc(self):
        balanced = self.class_weight == "balanced"
        return SVC(C=self.C, kernel="rbf", gamma=self.gamma, class_weight="balanced" if balanced else None,
                   cache_size=500)

    def _sample_weight(self, y):
        if isinstance(self.class_weight, dict):
            return np.array([self.class_weight.get(v, 1.0) for v in y], np.float64)
        return None

    def _problems(self, y):
        if len(self.classes_) == 2:
            return [(y == self.classes_[1]).astype(int)]
        return [(y == c).astype(int) for c in self.classes_]

    def fit(self, X, y, groups=None):
        X, y = validate_data(self, X, y, dtype=np.float64)
        check_classification_targets(y)
        if not (self.C > 0):
            raise ValueError(f"C == {self.C}, must be > 0.")
        if not (self.gamma > 0):
            raise ValueError(f"gamma == {self.gamma}, must be > 0.")
        self.classes_ = np.unique(y)
        if len(self.classes_) < 2:
            raise ValueError(f"needs samples of at least 2 classes; got {len(self.classes_)} class")
        if groups is not None and len(np.unique(groups)) >= 2:
            n = min(self.cv, len(np.unique(groups)))
            splits = list(GroupKFold(n_splits=n).split(X, y, groups))
        else:
            n_min = np.bincount(np.searchsorted(self.classes_, y)).min()
            n = max(2, min(self.cv, n_min))
            splits = list(StratifiedKFold(n, shuffle=True, random_state=self.random_state).split(X, y))
        sw = self._sample_weight(y)
        self.svms_, sig = [], []
        for target in self._problems(y):
            oof = np.full(len(y), np.nan)
            for tr, te in splits:
                if len(np.unique(target[tr])) < 2:
                    continue
                w = None if sw is None else sw[tr]
                oof[te] = self._svc().fit(X[tr], target[tr], sample_weight=w).decision_function(X[te])
            ok = ~np.isnan(oof)
            self.svms_.append(self._svc().fit(X, target, sample_weight=sw))
            if ok.sum() < 2 or len(np.unique(target[ok])) < 2:
                oof, ok = self.svms_[-1].decision_function(X), np.ones(len(y), bool)
            lr = LogisticRegression(C=1e4).fit(oof[ok, None], target[ok])
            # sklearn's sigmoid is 1/(1+exp(-(w f + b))): Platt A = -w, B = -b
            sig.append((-lr.coef_[0, 0], -lr.intercept_[0]))
        self.sigmoid_ = np.asarray(sig, np.float64)
        return self

    def raw_decision_function(self, X):
        """SVM decision values ``f``, (n, B): one column per binary problem."""
        check_is_fitted(self)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        return np.stack([s.decision_function(X) for s in self.svms_], axis=1)

    def decision_function(self, X):
        """Calibrated log-odds ``-(A f + B)``: (n,) for two classes, (n, n_classes) otherwise.

        Positive for two classes exactly when :meth:`predict` says the second
        class; for more, the largest column is the predicted class.
        """
        d = -(self.raw_decision_function(X) * self.sigmoid_[:, 0] + self.sigmoid_[:, 1])
        return d[:, 0] if len(self.classes_) == 2 else d

    def predict_proba(self, X):
        check_is_fitted(self)
        return sigmoid_probabilities(self.raw_decision_function(X), self.sigmoid_, len(self.classes_))

    def predict(self, X):
        check_is_fitted(self)
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]

    def to_arrays(self) -> SVMArrays:
        """The fitted model as plain arrays, support vectors shared between problems."""
        check_is_fitted(self)
        idx = np.unique(np.concatenate([s.support_ for s in self.svms_]))
        X = np.concatenate([s.support_vectors_ for s in self.svms_])
        order = np.concatenate([s.support_ for s in self.svms_])
        _, first = np.unique(order, return_index=True)
        sv = X[first]
        dual = np.zeros((len(self.svms_), len(idx)))
        for b, s in enumerate(self.svms_):
            dual[b, np.searchsorted(idx, s.support_)] = s.dual_coef_[0]
        intercept = np.array([s.intercept_[0] for s in self.svms_])
        return SVMArrays(sv, dual, intercept, self.sigmoid_.copy(), float(self.gamma), len(self.classes_))
