"""Tests of vinemap.occupancy: thresholds, classes, speck removal, downsampling."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vinemap.errors import UsageError
from vinemap.occupancy import (
    downsample_occupancy,
    occupancy_from_classes,
    occupancy_from_probability,
    remove_specks,
)

U, F, O = -1, 0, 100


# --------------------------------------------------------------------------- probability


@pytest.mark.parametrize(
    ("p", "expected"),
    [
        (0.0, F),
        (0.195, F),
        (0.196, F),  # exactly free_thresh: free (inclusive, nav2 main)
        (0.197, U),
        (0.5, U),
        (0.649, U),
        (0.65, O),  # exactly occupied_thresh: occupied (inclusive, nav2 main)
        (0.651, O),
        (1.0, O),
        (np.nan, U),
    ],
)
def test_probability_at_and_around_default_thresholds(p, expected):
    grid = occupancy_from_probability(np.array([[p]]))
    assert grid.dtype == np.int8
    assert grid[0, 0] == expected


def test_probability_custom_thresholds_exact_values():
    prob = np.array([[0.2, np.nextafter(0.2, 1), np.nextafter(0.6, 0), 0.6]])
    grid = occupancy_from_probability(prob, occupied_thresh=0.6, free_thresh=0.2)
    np.testing.assert_array_equal(grid, [[F, U, U, O]])


def test_probability_float32_compares_in_float32():
    prob = np.array([[0.65, 0.196]], dtype=np.float32)
    np.testing.assert_array_equal(occupancy_from_probability(prob), [[O, F]])


def test_probability_valid_mask_and_nodata_not_range_checked():
    prob = np.array([[0.9, -9999.0], [0.1, 0.9]])
    valid = np.array([[True, False], [True, False]])
    np.testing.assert_array_equal(occupancy_from_probability(prob, valid=valid), [[O, U], [F, U]])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"occupied_thresh": 1.5}, "occupied_thresh"),
        ({"occupied_thresh": -0.1}, "occupied_thresh"),
        ({"free_thresh": -0.1}, "free_thresh"),
        ({"free_thresh": float("nan")}, "free_thresh"),
        ({"occupied_thresh": "0.6"}, "occupied_thresh"),
        ({"occupied_thresh": 0.3, "free_thresh": 0.3}, "free_thresh"),
        ({"occupied_thresh": 0.3, "free_thresh": 0.5}, "free_thresh"),
        ({"valid": np.ones((2, 2), dtype=int)}, "valid"),
        ({"valid": np.ones((3, 2), dtype=bool)}, "valid"),
    ],
)
def test_probability_bad_arguments_name_the_parameter(kwargs, name):
    with pytest.raises(UsageError, match=name):
        occupancy_from_probability(np.full((2, 2), 0.5), **kwargs)


@pytest.mark.parametrize("prob", [np.full((2, 2), 1.5), np.full((2, 2), -0.5), np.zeros(4), np.zeros((2, 2, 3))])
def test_probability_bad_maps(prob):
    with pytest.raises(UsageError, match="prob"):
        occupancy_from_probability(prob)


@given(
    hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, max_side=8),
               elements=st.floats(0, 1)),
    st.floats(0, 0.49),
    st.floats(0.5, 1),
)
def test_probability_outputs_are_trinary_and_monotone(prob, free, occ):
    grid = occupancy_from_probability(prob, occupied_thresh=occ, free_thresh=free)
    assert grid.shape == prob.shape
    assert set(np.unique(grid)) <= {U, F, O}
    np.testing.assert_array_equal(grid == O, prob >= occ)
    np.testing.assert_array_equal(grid == F, prob <= free)


# --------------------------------------------------------------------------- classes

CLASSES = ("vineyard", "trees", "road", "other", "water")


def test_classes_known_values():
    class_map = np.array([[0, 1, 2], [3, 4, 0]])
    confidence = np.array([[0.9, 0.5, 0.7], [0.8, 0.9, 0.49]])
    grid = occupancy_from_classes(class_map, confidence, classes=CLASSES)
    np.testing.assert_array_equal(grid, [[O, O, F], [F, U, U]])


def test_classes_nan_confidence_and_valid_mask():
    class_map = np.array([[0, 2, 9]])
    confidence = np.array([[np.nan, 1.0, 1.0]])
    valid = np.array([[True, True, False]])  # label 9 is no-data: not checked
    grid = occupancy_from_classes(class_map, confidence, classes=CLASSES, valid=valid)
    np.testing.assert_array_equal(grid, [[U, F, U]])


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"occupied_classes": ("vineyard", "forest")}, "occupied_classes"),
        ({"free_classes": ("sea",)}, "free_classes"),
        ({"free_classes": "road"}, "free_classes"),
        ({"free_classes": ("road", "trees")}, "free_classes"),
        ({"min_confidence": 1.5}, "min_confidence"),
        ({"classes": ("vineyard", "vineyard")}, "classes"),
    ],
)
def test_classes_bad_arguments(kwargs, name):
    kwargs = {"classes": CLASSES, **kwargs}
    with pytest.raises(UsageError, match=name):
        occupancy_from_classes(np.zeros((2, 2), int), np.ones((2, 2)), **kwargs)


def test_classes_bad_arrays():
    with pytest.raises(UsageError, match="class_map"):
        occupancy_from_classes(np.array([[7]]), np.ones((1, 1)), classes=CLASSES)
    with pytest.raises(UsageError, match="class_map"):
        occupancy_from_classes(np.array([[0.0]]), np.ones((1, 1)), classes=CLASSES)
    with pytest.raises(UsageError, match="confidence"):
        occupancy_from_classes(np.zeros((2, 2), int), np.ones((2, 3)), classes=CLASSES)


# --------------------------------------------------------------------------- specks


def test_remove_specks_small_obstacles_become_free():
    grid = np.zeros((6, 6), np.int8)
    grid[0, 0] = O  # 1-cell speck
    grid[2:4, 2:4] = O  # 4-cell block
    grid[5, 5] = U
    out = remove_specks(grid, 3)
    expected = grid.copy()
    expected[0, 0] = F
    np.testing.assert_array_equal(out, expected)
    assert out is not grid


def test_remove_specks_uses_8_connectivity():
    grid = np.zeros((4, 4), np.int8)
    grid[0, 0] = grid[1, 1] = grid[2, 2] = O  # one diagonal component of 3 cells
    np.testing.assert_array_equal(remove_specks(grid, 3), grid)
    np.testing.assert_array_equal(remove_specks(grid, 4), np.zeros((4, 4), np.int8))


def test_remove_specks_fills_enclosed_holes_only():
    grid = np.zeros((7, 7), np.int8)
    grid[1:6, 1:6] = O
    grid[3, 3] = F  # hole enclosed by obstacle -> filled
    out = remove_specks(grid, 2)
    expected = grid.copy()
    expected[3, 3] = O
    np.testing.assert_array_equal(out, expected)

    at_edge = np.full((3, 3), O, np.int8)
    at_edge[0, 1] = F  # a small free region at the raster edge is not enclosed -> kept
    np.testing.assert_array_equal(remove_specks(at_edge, 2), at_edge)

    near_unknown = grid.copy()
    near_unknown[2, 2] = U  # the hole now touches unknown -> kept
    assert remove_specks(near_unknown, 2)[3, 3] == F


def test_remove_specks_zero_and_one_leave_grid_unchanged():
    rng = np.random.default_rng(0)
    grid = rng.choice(np.array([U, F, O], np.int8), size=(10, 10))
    for n in (0, 1):
        np.testing.assert_array_equal(remove_specks(grid, n), grid)


def test_remove_specks_bad_arguments():
    with pytest.raises(UsageError, match="min_cells"):
        remove_specks(np.zeros((2, 2), np.int8), -1)
    with pytest.raises(UsageError, match="min_cells"):
        remove_specks(np.zeros((2, 2), np.int8), 2.5)
    with pytest.raises(UsageError, match="grid"):
        remove_specks(np.full((2, 2), 50, np.int8), 2)


# --------------------------------------------------------------------------- downsample


def test_downsample_isolated_occupied_cell_survives():
    grid = np.zeros((8, 8), np.int8)
    grid[5, 6] = O
    out = downsample_occupancy(grid, 4)
    np.testing.assert_array_equal(out, [[F, F], [F, O]])


def test_downsample_free_only_if_all_free():
    grid = np.zeros((4, 4), np.int8)
    grid[0, 0] = U
    grid[3, 3] = U
    grid[2, 2] = O
    np.testing.assert_array_equal(downsample_occupancy(grid, 2), [[U, F], [F, O]])


def test_downsample_ragged_edges_kept():
    grid = np.zeros((5, 7), np.int8)
    grid[4, 6] = O  # the bottom-right partial block holds one in-raster cell
    grid[0, 6] = U
    out = downsample_occupancy(grid, 3)
    assert out.shape == (2, 3)
    np.testing.assert_array_equal(out, [[F, F, U], [F, F, O]])
    # partial blocks are judged on their in-raster cells only: all free -> free
    np.testing.assert_array_equal(downsample_occupancy(np.zeros((5, 7), np.int8), 3), np.zeros((2, 3)))


def test_downsample_factor_one_is_a_copy_and_bad_factor_refused():
    grid = np.array([[U, F], [O, F]], np.int8)
    out = downsample_occupancy(grid, 1)
    np.testing.assert_array_equal(out, grid)
    assert out is not grid
    for bad in (0, -2, 1.5, True):
        with pytest.raises(UsageError, match="factor"):
            downsample_occupancy(grid, bad)


@given(
    hnp.arrays(np.int8, hnp.array_shapes(min_dims=2, max_dims=2, max_side=12),
               elements=st.sampled_from([U, F, O])),
    st.integers(1, 5),
)
def test_downsample_matches_block_definition(grid, factor):
    out = downsample_occupancy(grid, factor)
    rows, cols = grid.shape
    assert out.shape == (-(-rows // factor), -(-cols // factor))
    for r in range(out.shape[0]):
        for c in range(out.shape[1]):
            block = grid[r * factor:(r + 1) * factor, c * factor:(c + 1) * factor]
            want = O if (block == O).any() else F if (block == F).all() else U
            assert out[r, c] == want


def test_downsample_memory_does_not_grow_with_the_factor():
    """A 200 x 200 grid at factor 20000 (--map-resolution 5000 on a 0.25 m tile) is one cell, computed without
    padding the grid to 20000 x 20000 (it took 1 GB)."""
    import tracemalloc

    from vinemap.occupancy import downsample_occupancy

    g = np.zeros((200, 200), np.int8)
    g[5, 7] = 100
    tracemalloc.start()
    try:
        coarse = downsample_occupancy(g, 20000)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert coarse.tolist() == [[100]]
    assert peak < 2_000_000


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("min_cells", [2, 5, 9])
def test_remove_specks_in_blocks_equals_whole_grid(monkeypatch, seed, min_cells):
    """Grids larger than SPECK_BLOCK are cleaned block by block, with the whole grid's result."""
    import vinemap.occupancy as occ

    rng = np.random.default_rng(seed)
    # blobs of every size, holes, unknown patches, on 100 x 130 cells
    base = rng.random((25, 33)) < 0.45
    grid = np.where(np.kron(base, np.ones((4, 4), bool))[:100, :130], 100, 0).astype(np.int8)
    grid[rng.random(grid.shape) < 0.12] = 0
    grid[rng.random(grid.shape) < 0.08] = 100
    grid[rng.random(grid.shape) < 0.01] = -1
    whole = remove_specks(grid, min_cells)
    assert not np.array_equal(whole, grid)
    monkeypatch.setattr(occ, "SPECK_BLOCK", 40)  # 3 x 4 blocks, windows min_cells wider on each side
    blocked = remove_specks(grid, min_cells)
    assert np.array_equal(blocked, whole)
    inplace = grid.copy()
    assert remove_specks(inplace, min_cells, out=inplace) is inplace
    assert np.array_equal(inplace, whole)
