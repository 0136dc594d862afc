import numpy as np
import pytest
from sklearn.utils.estimator_checks import parametrize_with_checks

from vinemap.classifier import VineyardClassifier, sigmoid_probabilities


@parametrize_with_checks(
    [VineyardClassifier(cv=2)],
    expected_failed_checks=lambda est: {
        "check_class_weight_classifiers": "probabilities are recalibrated on out-of-fold decisions without "
        "class weights, which undoes extreme class weights by design",
    },
)
def test_sklearn_compatible(estimator, check):
    check(estimator)


def _blobs(n_classes, seed=0):
    rng = np.random.default_rng(seed)
    centres = rng.random((n_classes, 6)) * 3
    X = np.concatenate([c + 0.4 * rng.standard_normal((60, 6)) for c in centres])
    y = np.repeat(np.arange(n_classes), 60)
    return X, y


@pytest.mark.parametrize("n_classes", [2, 4])
def test_arrays_reproduce_sklearn_decisions(n_classes):
    X, y = _blobs(n_classes)
    clf = VineyardClassifier(C=3.0, gamma=0.5).fit(X, y)
    arr = clf.to_arrays()
    assert arr.dual_coef.shape[0] == (1 if n_classes == 2 else n_classes)
    np.testing.assert_allclose(arr.decision_function(X), clf.raw_decision_function(X), atol=1e-10)
    np.testing.assert_allclose(arr.predict_proba(X), clf.predict_proba(X), atol=1e-10)
    p = clf.predict_proba(X)
    np.testing.assert_allclose(p.sum(1), 1.0)
    assert (clf.predict(X) == y).mean() > 0.9


def test_calibration_is_monotone_and_oriented():
    X, y = _blobs(2)
    clf = VineyardClassifier().fit(X, y)
    d = clf.raw_decision_function(X)[:, 0]
    p = clf.predict_proba(X)[:, 1]
    np.testing.assert_array_equal(clf.decision_function(X) > 0, p > 0.5)
    order = np.argsort(d)
    assert np.all(np.diff(p[order]) >= -1e-12)  # higher decision -> higher probability
    assert p[y == 1].mean() > 0.8 and p[y == 0].mean() < 0.2


def test_groups_are_used_for_calibration_folds():
    X, y = _blobs(2)
    groups = np.tile([0, 1, 2], len(y) // 3)
    a = VineyardClassifier().fit(X, y, groups=groups).sigmoid_
    b = VineyardClassifier().fit(X, y).sigmoid_
    assert a.shape == b.shape == (1, 2)
    assert not np.allclose(a, b)


def test_sigmoid_probabilities_uniform_when_all_zero():
    sig = np.array([[1.0, 800.0]] * 4)  # exp(800) -> p = 0 for every class
    p = sigmoid_probabilities(np.zeros((1, 4)), sig, 4)
    np.testing.assert_allclose(p, 0.25)


@pytest.mark.parametrize("param,value,msg", [("C", 0.0, "C == 0.0"), ("gamma", -1.0, "gamma == -1.0")])
def test_bad_hyperparameters(param, value, msg):
    X, y = _blobs(2)
    with pytest.raises(ValueError, match=msg):
        VineyardClassifier(**{param: value}).fit(X, y)
