import numpy as np
import pytest

from vinemap.evaluate import confusion_matrix, score_labels


def test_confusion_skips_void():
    t = np.array([0, 1, 1, 255, 2])
    p = np.array([0, 1, 0, 1, 2])
    assert confusion_matrix(t, p, 3).tolist() == [[1, 0, 0], [1, 1, 0], [0, 0, 1]]


def test_score_four_classes_known_values():
    truth = np.array([[1, 1, 1, 0], [2, 3, 0, 255]], np.uint8)
    pred = np.array([[1, 1, 0, 0], [1, 0, 0, 2]], np.uint8)
    r = score_labels(truth, pred, ("other", "vineyard", "trees", "road"))
    assert r["pixels"] == 7
    assert r["accuracy"] == pytest.approx(4 / 7)
    v = r["vineyard"]
    assert (v["tp"], v["fp"], v["fn"], v["tn"]) == (2, 1, 1, 3)
    assert v["precision"] == pytest.approx(2 / 3) and v["recall"] == pytest.approx(2 / 3)
    assert v["accuracy"] == pytest.approx(5 / 7)
    o = r["classes"]["other"]
    assert (o["tp"], o["fp"], o["fn"]) == (2, 2, 0)
    assert r["classes"]["road"]["f1"] == 0.0
    assert r["confusion"]["labels"] == ["other", "vineyard", "trees", "road"]
    assert sum(map(sum, r["confusion"]["matrix"])) == 7


def test_two_class_view_folds_trees_and_road_into_other():
    truth = np.array([0, 1, 2, 3], np.uint8)
    pred = np.array([0, 1, 0, 0], np.uint8)
    r = score_labels(truth, pred, ("other", "vineyard"))
    assert r["accuracy"] == 1.0 and r["vineyard"]["f1"] == 1.0


def test_structure_counts_as_other_in_pixel_scores():
    # mask label 4 (structure) has no SVM class: "other" for 2 and for 4 classes
    truth = np.array([0, 1, 4, 4, 255], np.uint8)
    pred = np.array([0, 1, 0, 1, 1], np.uint8)
    r2 = score_labels(truth, pred, ("other", "vineyard"))
    r4 = score_labels(truth, pred, ("other", "vineyard", "trees", "road"))
    for r in (r2, r4):
        assert r["pixels"] == 4 and r["accuracy"] == pytest.approx(3 / 4)
        assert r["classes"]["other"]["tp"] == 2 and r["classes"]["other"]["fn"] == 1


def test_shape_mismatch():
    with pytest.raises(ValueError, match="mask shape"):
        score_labels(np.zeros((2, 2)), np.zeros((2, 3)), ("other", "vineyard"))
