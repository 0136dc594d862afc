import numpy as np

from vinemap.training import THIN_CLASS_PURITY, map_labels, sample_blocks


def test_map_labels_two_classes():
    m = np.array([[0, 1, 2, 3, 4, 255]], np.uint8)
    assert map_labels(m, 2).tolist() == [[0, 1, 0, 0, 0, 255]]
    assert map_labels(m, 4).tolist() == [[0, 1, 2, 3, 0, 255]]  # structure: no SVM class, other


def test_sample_blocks_purity_and_void():
    lab = np.zeros((40, 40), np.uint8)
    lab[:, 20:] = 1
    lab[30:, :10] = 255
    c, k = sample_blocks(lab, 10, stride=10, n_classes=2, purity=0.9)
    # block centres on a 10 px grid, fully inside the tile
    assert set(map(tuple, c)) <= {(r, q) for r in (5, 15, 25, 35) for q in (5, 15, 25, 35)}
    for (r, q), cls in zip(c, k):
        block = lab[r - 5:r + 5, q - 5:q + 5]
        labelled = block[block != 255]
        assert (labelled == cls).mean() >= 0.9
    # the all-void block at (35, 5) is skipped; the mixed column at 20 has none
    assert (35, 5) not in set(map(tuple, c))
    assert k.tolist().count(1) == 8 and k.tolist().count(0) == 7


def test_thin_road_blocks_use_their_own_purity():
    lab = np.zeros((48, 96), np.uint8)
    lab[:, 40:60] = 3  # a 20 px (5 m) road through a field, under half of a 48 px window
    road = {3: THIN_CLASS_PURITY["road"]}
    c, k = sample_blocks(lab, 48, stride=8, n_classes=4, purity=0.75, class_purity=road)
    assert 3 in k.tolist()
    for (r, q), cls in zip(c, k):
        share = (lab[r - 24:r + 24, q - 24:q + 24] == 3).mean()
        assert (cls == 3) == (share >= 0.35)
    c2, k2 = sample_blocks(lab, 48, stride=8, n_classes=4, purity=0.75)
    assert 3 not in k2.tolist()


def test_max_per_class_is_seeded():
    lab = np.zeros((100, 100), np.uint8)
    a = sample_blocks(lab, 10, stride=5, n_classes=2, max_per_class=7, rng=np.random.default_rng(3))
    b = sample_blocks(lab, 10, stride=5, n_classes=2, max_per_class=7, rng=np.random.default_rng(3))
    assert len(a[1]) == 7 and np.array_equal(a[0], b[0])
