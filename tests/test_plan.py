"""Tests of vinemap.plan: free space, grid A*, OMPL planners, path validation, navigability checks."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from vinemap.errors import NoPathError, UsageError
from vinemap.plan import (
    OMPL_PLANNERS,
    PlanResult,
    astar_path,
    cell_to_xy,
    check_navigability,
    free_components,
    free_space,
    ompl_path,
    plan,
    segment_is_free,
    validate_path,
    xy_to_cell,
)

R2 = math.sqrt(2)
O = 100


def mask(rows: list[str]) -> np.ndarray:
    """'.' free, '#' blocked."""
    return np.array([[ch == "." for ch in row] for row in rows], bool)


def grid_of(rows: list[str]) -> np.ndarray:
    """'.' free, '#' occupied, '?' unknown."""
    table = {".": 0, "#": O, "?": -1}
    return np.array([[table[ch] for ch in row] for row in rows], np.int8)


def two_rooms(h=30, w=40, gap=None) -> np.ndarray:
    g = np.zeros((h, w), np.int8)
    g[:, w // 2] = O
    if gap is not None:
        g[gap[0]:gap[1], w // 2] = 0
    return g


def reference_length(free: np.ndarray, start, goal) -> float:
    """Shortest path by scipy's Dijkstra on the 8-connected graph, corner-cutting edges removed."""
    h, w = free.shape
    idx = np.arange(h * w).reshape(h, w)
    src, dst, cost = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = max(0, -dr), h - max(0, dr)
        c0, c1 = max(0, -dc), w - max(0, dc)
        a = (slice(r0, r1), slice(c0, c1))
        b = (slice(r0 + dr, r1 + dr), slice(c0 + dc, c1 + dc))
        ok = free[a] & free[b]
        if dr and dc:
            ok &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        src.append(idx[a][ok])
        dst.append(idx[b][ok])
        cost.append(np.full(ok.sum(), R2 if dr and dc else 1.0))
    graph = coo_matrix((np.concatenate(cost), (np.concatenate(src), np.concatenate(dst))),
                       shape=(h * w, h * w)).tocsr()
    d = dijkstra(graph, directed=False, indices=start[0] * w + start[1])
    return float(d[goal[0] * w + goal[1]])


def check_grid_path(free, path, start, goal, length):
    path = np.asarray(path)
    assert path.dtype.kind == "i"
    assert tuple(path[0]) == tuple(start) and tuple(path[-1]) == tuple(goal)
    steps = np.diff(path, axis=0)
    assert (np.abs(steps).max(axis=1) == 1).all()  # 8-connected unit moves
    assert free[path[:, 0], path[:, 1]].all()
    for (r, c), (dr, dc) in zip(path[:-1], steps):
        if dr and dc:  # no corner cutting
            assert free[r + dr, c] and free[r, c + dc]
    assert length == pytest.approx(np.hypot(*steps.T).sum(), abs=1e-12)


# --------------------------------------------------------------------------- free space
def test_free_space_radius_zero_blocks_exactly_the_obstacles():
    g = grid_of(["..#", "?..", "..."])
    np.testing.assert_array_equal(free_space(g, resolution=0.1), mask(["..#", "#..", "..."]))
    np.testing.assert_array_equal(free_space(g, resolution=0.1, unknown="free"), mask(["..#", "...", "..."]))


def test_free_space_inflation_known_distances():
    g = np.zeros((9, 9), np.int8)
    g[4, 4] = O
    dist = np.hypot(*np.mgrid[-4:5, -4:5])
    # 0.3 m at 0.1 m/cell: 0.3 / 0.1 < 3 in floats, yet cells exactly 3 cells away are blocked
    free = free_space(g, robot_radius=0.3, resolution=0.1)
    np.testing.assert_array_equal(free, dist > 3)
    assert not free[4, 1] and not free[1, 4] and free[4, 0]
    assert not free[2, 2] and free[1, 2]  # distances sqrt(8) = 2.83 and sqrt(13) = 3.61
    free1 = free_space(g, robot_radius=0.1, resolution=0.1)
    np.testing.assert_array_equal(free1, dist > 1)  # 4-neighbours blocked, diagonals (sqrt 2) free
    free15 = free_space(g, robot_radius=1.5, resolution=1.0)
    np.testing.assert_array_equal(free15, dist > 1.5)  # diagonals now blocked too
    assert not free15[3, 3] and free15[2, 4]


def test_free_space_no_obstacle_and_unknown_inflation():
    assert free_space(np.zeros((3, 4), np.int8), robot_radius=5.0, resolution=1.0).all()
    g = grid_of(["?....", "....."])
    assert free_space(g, robot_radius=1.0, resolution=1.0, unknown="free").all()
    np.testing.assert_array_equal(free_space(g, robot_radius=1.0, resolution=1.0), mask(["##...", "#...."]))


@pytest.mark.parametrize("radius", [-0.1, float("nan"), float("inf"), "x"])
def test_free_space_rejects_bad_radius(radius):
    with pytest.raises(UsageError, match="robot_radius"):
        free_space(np.zeros((2, 2), np.int8), robot_radius=radius, resolution=0.1)


@pytest.mark.parametrize("kwargs, match", [
    ({"resolution": 0.0}, "resolution"),
    ({"resolution": float("nan")}, "resolution"),
    ({"resolution": 0.1, "unknown": "maybe"}, "unknown"),
])
def test_free_space_rejects_bad_options(kwargs, match):
    with pytest.raises(UsageError, match=match):
        free_space(np.zeros((2, 2), np.int8), **kwargs)


@pytest.mark.parametrize("grid, match", [
    (np.zeros((2, 2), np.float32), "integers"),
    (np.zeros(4, np.int8), "shape"),
    (np.array([[0, 101]], np.int16), "101"),
    (np.array([[0, -2]], np.int8), "-2"),
])
def test_free_space_rejects_bad_grids(grid, match):
    with pytest.raises(UsageError, match=match):
        free_space(grid, resolution=1.0)


def test_free_components_are_4_connected_and_sorted_by_size():
    f = mask([".#...",
              "#.#..",
              "..#.."])
    labels, sizes = free_components(f)
    assert sizes.tolist() == [7, 3, 1]
    assert labels[0, 0] == 3 and labels[1, 1] == 2 and labels[0, 3] == 1
    assert labels[1, 1] != labels[0, 0]  # diagonal-only contact is no connection
    assert (labels[~f] == 0).all()
    labels, sizes = free_components(np.zeros((2, 2), bool))
    assert sizes.tolist() == [] and not labels.any()


# --------------------------------------------------------------------------- A*
def test_astar_unique_path_around_an_obstacle():
    f = mask(["...",
              ".#.",
              "#.."])
    path, length = astar_path(f, (0, 0), (2, 2))
    assert path.tolist() == [[0, 0], [0, 1], [0, 2], [1, 2], [2, 2]]
    assert length == 4.0


def test_astar_diagonal_corridor():
    f = np.abs(np.subtract.outer(np.arange(5), np.arange(5))) <= 1
    path, length = astar_path(f, (0, 0), (4, 4))
    assert path.tolist() == [[0, 0], [1, 1], [2, 2], [3, 3], [4, 4]]
    assert length == pytest.approx(4 * R2)


def test_astar_wall_with_gap_known_length():
    f = mask(["..#..",
              "..#..",
              "..#..",
              ".....",
              "....."])
    path, length = astar_path(f, (0, 0), (0, 4))
    # down to row 3 left of the wall (2 + sqrt 2), two steps through (3, 2), back up (2 + sqrt 2)
    assert length == pytest.approx(6 + 2 * R2)
    check_grid_path(f, path, (0, 0), (0, 4), length)
    assert [3, 2] in path.tolist()
    again, _ = astar_path(f, (0, 0), (0, 4))
    np.testing.assert_array_equal(path, again)  # deterministic


def test_astar_does_not_cut_corners():
    f = mask(["...",
              ".#.",
              "..."])
    path, length = astar_path(f, (0, 1), (1, 2))
    assert path.tolist() == [[0, 1], [0, 2], [1, 2]]  # not the diagonal past the obstacle corner
    assert length == 2.0
    with pytest.raises(NoPathError, match="not reachable"):
        astar_path(mask([".#", "#."]), (0, 0), (1, 1))  # only a corner joins the two cells


def test_astar_diagonal_staircase_wall_separates():
    f = ~np.eye(8, dtype=bool)[:, ::-1]  # anti-diagonal wall of cells touching at corners
    with pytest.raises(NoPathError, match=r"goal \(row 7, col 7\) not reachable from start \(row 0, col 0\)"):
        astar_path(f, (0, 0), (7, 7))
    assert len(free_components(f)[1]) == 2


def test_astar_start_equals_goal():
    path, length = astar_path(np.ones((3, 3), bool), (1, 2), (1, 2))
    assert path.tolist() == [[1, 2]] and length == 0.0


@pytest.mark.parametrize("start, goal, match", [
    ((0, 1), (2, 2), r"start \(row 0, col 1\) is inside an obstacle"),
    ((0, 0), (0, 1), r"goal \(row 0, col 1\) is inside an obstacle"),
    ((-1, 0), (2, 2), r"start \(row -1, col 0\) is outside the grid of 3 x 3 cells \(width x height\)"),
    ((0, 0), (3, 0), r"goal \(row 3, col 0\) is outside the grid"),
    ((0, 0), (0, 2), r"goal \(row 0, col 2\) not reachable from start \(row 0, col 0\)"),
])
def test_astar_no_path_messages(start, goal, match):
    f = mask([".#.",
              ".#.",
              ".#."])
    with pytest.raises(NoPathError, match=match):
        astar_path(f, start, goal)


@pytest.mark.parametrize("start", [(0.5, 0), (float("nan"), 0), (1,), "ab"])
def test_astar_rejects_bad_points(start):
    with pytest.raises(UsageError, match="start"):
        astar_path(np.ones((3, 3), bool), start, (0, 0))


def test_astar_rejects_non_boolean_mask():
    with pytest.raises(UsageError, match="boolean"):
        astar_path(np.ones((3, 3), np.int8), (0, 0), (1, 1))


def test_astar_matches_dijkstra_on_random_grids():
    rng = np.random.default_rng(42)
    checked = 0
    for _ in range(40):
        h, w = rng.integers(4, 25, size=2)
        f = rng.random((h, w)) > rng.uniform(0.1, 0.45)
        cells = np.argwhere(f)
        if len(cells) < 2:
            continue
        a, b = cells[rng.choice(len(cells), 2, replace=False)]
        ref = reference_length(f, a, b)
        if math.isinf(ref):
            with pytest.raises(NoPathError):
                astar_path(f, a, b)
            continue
        path, length = astar_path(f, a, b)
        assert length == pytest.approx(ref, abs=1e-9)
        check_grid_path(f, path, a, b, length)
        validate_path(f, path, exact=True)
        checked += 1
    assert checked >= 20


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 12), st.integers(2, 12), st.integers(0, 2**32 - 1), st.floats(0.0, 0.5))
def test_astar_optimal_property(h, w, seed, density):
    rng = np.random.default_rng(seed)
    f = rng.random((h, w)) >= density
    f[0, 0] = f[-1, -1] = True
    ref = reference_length(f, (0, 0), (h - 1, w - 1))
    try:
        path, length = astar_path(f, (0, 0), (h - 1, w - 1))
    except NoPathError:
        assert math.isinf(ref)
        return
    assert length == pytest.approx(ref, abs=1e-9)
    check_grid_path(f, path, (0, 0), (h - 1, w - 1), length)


@pytest.mark.slow
def test_astar_1000x1000_is_fast():
    g = np.zeros((1000, 1000), np.int8)
    for r in range(20, 980, 25):  # vine rows with headlands
        g[r:r + 5, 100:900] = O
    free = free_space(g, robot_radius=0.3, resolution=0.1)
    t0 = time.perf_counter()
    path, length = astar_path(free, (5, 500), (994, 520))
    assert time.perf_counter() - t0 < 5.0
    assert length == pytest.approx(reference_length(free, (5, 500), (994, 520)), abs=1e-6)


# --------------------------------------------------------------------------- validation
def test_validate_path_accepts_free_paths_and_allowed_diagonals():
    f = mask([".....",
              ".#...",
              "....."])
    validate_path(f, [(0, 0), (0, 2), (2, 2)])
    validate_path(f, [(0, 2), (1, 3), (2, 4)], exact=True)  # diagonals with free orthogonal neighbours
    validate_path(f, [(0.2, 0.0)])  # a single point


def test_validate_path_rejects_a_segment_through_an_obstacle():
    f = mask(["...",
              ".#.",
              "..."])
    with pytest.raises(NoPathError, match=r"cell \(row 1, col 1\), blocked\) on segment 1 from \(row 0, col 2\) to \(row 2, col 0\)"):
        validate_path(f, [(0, 0), (0, 2), (2, 0)])


@pytest.mark.parametrize("call, match", [
    (lambda f: astar_path(f, (0, 0), (0, 7)), r"goal \(row 0, col 7\) is outside the grid of 7 x 3 cells "
                                              r"\(width x height\)"),
    (lambda f: astar_path(f, (5, 0), (0, 0)), r"start \(row 5, col 0\) is outside the grid of 7 x 3 cells"),
    (lambda f: ompl_path(f, (0, 0), (0, 6.6)), r"goal \(row 0, col 6.6\) is outside the grid of 7 x 3 cells "
                                               r"\(width x height\)"),
    (lambda f: ompl_path(~f, (0, 0), (2, 6), time_limit=0.05),
     r"start \(row 0, col 0\) \(cell \(row 0, col 0\)\) is inside an obstacle"),
])
def test_plan_messages_name_the_axes_as_info_does(call, match):
    """Issue 23: plan's errors gave cells as bare (row, col) pairs and the grid as "H x W", while `vinemap info`
    says "W x H cells (width x height)": a 3-row, 7-column grid read as 3 x 7. Both now name their axes."""
    f = np.ones((3, 7), bool)
    with pytest.raises(NoPathError, match=match):
        call(f)


def test_validate_path_rejects_points_outside_the_grid():
    f = np.ones((3, 3), bool)
    validate_path(f, [(-0.5, -0.5), (2.5, 2.5)])  # the outer edge still belongs to the grid
    with pytest.raises(NoPathError, match="outside the grid"):
        validate_path(f, [(0, 0), (0, 3)])
    with pytest.raises(NoPathError, match="outside the grid"):
        validate_path(f, [(-0.6, 0)])


def test_validate_path_sampling_step_and_exact_mode():
    g = mask(["....",
              "..#.",
              "...."])
    sliver = [(0.35, 2.0), (0.75, 3.0)]  # clips 0.13 cells of blocked (1, 2) near its corner
    validate_path(g, sliver)  # 0.5-cell samples miss it
    with pytest.raises(NoPathError):
        validate_path(g, sliver, step=0.05)
    with pytest.raises(NoPathError, match="segment 0 .* touches a blocked cell"):
        validate_path(g, sliver, exact=True)
    diag = mask([".#",
                 "#."])
    validate_path(diag, [(0, 0), (1, 1)])  # sampling: the corner point lands in a free cell
    with pytest.raises(NoPathError, match="touches a blocked cell"):
        validate_path(diag, [(0, 0), (1, 1)], exact=True)


@pytest.mark.parametrize("path, step, match", [
    (np.zeros((0, 2)), 0.5, "K >= 1"),
    (np.zeros((3,)), 0.5, r"\(K, 2\)"),
    ([(0, 0), (np.nan, 0)], 0.5, "NaN"),
    ([(0, 0)], 0.0, "step"),
])
def test_validate_path_rejects_malformed_input(path, step, match):
    with pytest.raises(UsageError, match=match):
        validate_path(np.ones((2, 2), bool), path, step=step)


def test_segment_is_free_is_exact_and_conservative():
    f = mask(["..#",
              "...",
              "..."])
    assert segment_is_free(f, (0, 0), (2, 2))
    assert segment_is_free(f, (2, 0), (0, 1))
    assert not segment_is_free(f, (1, 1), (0, 2))  # ends in the blocked cell
    assert not segment_is_free(f, (0, 1), (1, 2))  # passes the corner of blocked (0, 2)
    assert not segment_is_free(f, (0.0, 1.0), (0.0, 1.5))  # touches the blocked cell's edge
    assert segment_is_free(f, (0.0, 1.0), (0.0, 1.45))
    assert not segment_is_free(f, (2, 0), (2, 3))  # leaves the grid
    assert segment_is_free(f, (2, -0.5), (2, 2.5))  # the outer edge belongs to the grid
    g = mask(["....",
              "..#.",
              "...."])
    assert not segment_is_free(g, (0.35, 2.0), (0.75, 3.0))  # a thin sliver of a blocked corner
    assert segment_is_free(g, (0.25, 2.0), (0.65, 3.0))  # passes just above the corner


# --------------------------------------------------------------------------- coordinates
def test_cell_xy_convention_top_row_is_highest_y():
    shape, res, origin = (4, 6), 0.5, (10.0, 20.0, 0.0)
    x, y = cell_to_xy([0, 3, 0], [0, 0, 5], resolution=res, origin=origin, shape=shape)
    np.testing.assert_allclose(x, [10.25, 10.25, 12.75])
    np.testing.assert_allclose(y, [21.75, 20.25, 21.75])
    rows, cols = np.mgrid[0:4, 0:6]
    x, y = cell_to_xy(rows, cols, resolution=res, origin=origin, shape=shape)
    r2, c2 = xy_to_cell(x, y, resolution=res, origin=origin, shape=shape)
    np.testing.assert_array_equal(r2, rows)
    np.testing.assert_array_equal(c2, cols)
    # boundaries: lower-left corner is in the bottom-left cell; the top edge is outside
    assert tuple(map(int, xy_to_cell(10.0, 20.0, resolution=res, origin=origin, shape=shape))) == (3, 0)
    assert int(xy_to_cell(10.0, 22.0, resolution=res, origin=origin, shape=shape)[0]) == -1


def test_coordinate_helpers_reject_bad_input():
    with pytest.raises(UsageError, match="yaw"):
        cell_to_xy(0, 0, resolution=1.0, origin=(0, 0, 0.5), shape=(2, 2))
    with pytest.raises(UsageError, match="origin"):
        xy_to_cell(0, 0, resolution=1.0, origin=(0,), shape=(2, 2))
    with pytest.raises(UsageError, match="finite"):
        xy_to_cell(float("nan"), 0, resolution=1.0, origin=(0, 0), shape=(2, 2))


# --------------------------------------------------------------------------- OMPL
def test_ompl_rrtconnect_three_seeds_find_valid_paths():
    f = ~two_rooms(gap=(12, 16)).astype(bool)
    for seed in range(3):
        path, stats = ompl_path(f, (2, 2), (27, 37), seed=seed, time_limit=2.0)
        assert path.dtype == float and path.shape[1] == 2
        np.testing.assert_array_equal(path[0], (2, 2))
        np.testing.assert_array_equal(path[-1], (27, 37))
        validate_path(f, path, step=0.1, exact=True)
        assert stats.status == "Exact solution" and stats.n_states >= 2
        assert stats.length_cells == pytest.approx(np.hypot(*np.diff(path, axis=0).T).sum())
        assert stats.length_cells >= math.hypot(25, 35) - 1e-9


def test_ompl_seed_makes_rrtconnect_repeatable():
    f = ~two_rooms(gap=(12, 16)).astype(bool)
    a, _ = ompl_path(f, (2, 2), (27, 37), seed=11)
    b, _ = ompl_path(f, (2, 2), (27, 37), seed=11)
    np.testing.assert_array_equal(a, b)


def test_ompl_does_not_slip_through_a_diagonal_wall():
    f = ~np.eye(12, dtype=bool)[:, ::-1]  # cells of the wall touch only at corners
    with pytest.raises(NoPathError, match="no exact path"):
        ompl_path(f, (0, 0), (11, 11), seed=1, time_limit=0.2)


def test_ompl_unreachable_and_blocked_endpoints():
    f = ~two_rooms().astype(bool)
    with pytest.raises(NoPathError, match=r"rrtconnect found no exact path .* within 0.1 s"):
        ompl_path(f, (2, 2), (27, 37), seed=0, time_limit=0.1)
    with pytest.raises(NoPathError, match="inside an obstacle"):
        ompl_path(f, (0, 20), (27, 37))
    with pytest.raises(NoPathError, match="outside the grid"):
        ompl_path(f, (2, 2), (30, 0))


def test_ompl_start_equals_goal():
    path, stats = ompl_path(np.ones((3, 3), bool), (1, 1), (1, 1))
    assert path.tolist() == [[1.0, 1.0]] and stats.length_cells == 0.0


@pytest.mark.parametrize("kwargs, match", [
    ({"planner": "rrt"}, "planner"),
    ({"time_limit": 0}, "time_limit"),
    ({"time_limit": float("nan")}, "time_limit"),
    ({"cost_threshold": -1.0}, "cost_threshold"),
])
def test_ompl_rejects_bad_options(kwargs, match):
    with pytest.raises(UsageError, match=match):
        ompl_path(np.ones((3, 3), bool), (0, 0), (2, 2), **kwargs)


@pytest.mark.parametrize("planner", ["rrtstar", "bitstar", "prmstar"])
def test_ompl_optimising_planners_stop_at_cost_threshold(planner):
    f = ~two_rooms(gap=(12, 16)).astype(bool)
    t0 = time.perf_counter()
    path, stats = ompl_path(f, (2, 2), (27, 37), planner=planner, seed=3, time_limit=5.0,
                            cost_threshold=80.0)
    assert time.perf_counter() - t0 < 4.0  # stopped early, not after the 5 s budget
    validate_path(f, path)
    assert stats.length_cells <= 80.0


@pytest.mark.slow
@pytest.mark.parametrize("planner", OMPL_PLANNERS)
def test_ompl_success_rate_over_seeds(planner):
    g = np.zeros((60, 80), np.int8)
    for c in (20, 40, 60):  # three walls, alternating gaps
        g[:, c] = O
    g[50:56, 20] = g[4:10, 40] = g[50:56, 60] = 0
    f = ~g.astype(bool)
    # optimising planners stop at the first solution under a generous cost bound; the time budget
    # only matters on a loaded machine
    ok = 0
    for seed in range(10):
        try:
            path, _ = ompl_path(f, (30, 5), (30, 75), planner=planner, seed=seed, time_limit=3.0,
                                cost_threshold=None if planner == "rrtconnect" else 400.0)
        except NoPathError:
            continue
        validate_path(f, path, exact=True)
        ok += 1
    assert ok >= 9


# --------------------------------------------------------------------------- plan()
def test_plan_astar_in_map_frame():
    g = grid_of(["....",
                 ".#..",
                 "...."])
    origin = (100.0, 200.0, 0.0)
    r = plan(g, (100.05, 200.25), (100.35, 200.25), resolution=0.1, origin=origin)
    assert isinstance(r, PlanResult) and r.planner == "astar"
    assert r.path_cells.tolist() == [[0, 0], [0, 1], [0, 2], [0, 3]]
    np.testing.assert_allclose(r.path_xy, [[100.05, 200.25], [100.15, 200.25], [100.25, 200.25],
                                           [100.35, 200.25]])
    assert r.length_m == pytest.approx(0.3)
    assert r.n_states >= 3 and r.time_s >= 0
    pix = plan(g, (0, 0), (3.7, 0.2), resolution=0.1, origin=origin, pixels=True)
    np.testing.assert_array_equal(pix.path_cells, r.path_cells)


def test_plan_rrtconnect_snaps_to_cell_centres():
    g = two_rooms(gap=(12, 16))
    r = plan(g, (0.23, 2.77), (3.71, 0.28), resolution=0.1, origin=(0, 0), planner="rrtconnect", seed=0)
    np.testing.assert_allclose(r.path_xy[0], (0.25, 2.75))
    np.testing.assert_allclose(r.path_xy[-1], (3.75, 0.25))
    assert r.path_cells.dtype == float
    validate_path(free_space(g, resolution=0.1), r.path_cells)


@pytest.mark.parametrize("start, kwargs, match", [
    ((0.05, 0.25), {}, r"start \(0.05, 0.25\) m \(row 0, col 0\) is inside an obstacle\."),
    ((0.15, 0.25), {"robot_radius": 0.1},
     r"start \(0.15, 0.25\) m \(row 0, col 1\) is inside an obstacle inflated by the robot radius 0.1 m"),
    ((0.05, 0.15), {}, r"is in unknown space .*--unknown free"),
    ((0.45, 0.15), {}, r"start \(0.45, 0.15\) m is outside the map \(x 0..0.4 m, y 0..0.3 m\)"),
    ((2, 0), {"pixels": True}, r"start pixel \(2, 0\) \(row 0, col 2\) is inside an obstacle"),
    ((4, 0), {"pixels": True}, r"start pixel \(4, 0\) is outside the map \(columns 0..3, rows 0..2\)"),
])
def test_plan_explains_bad_endpoints(start, kwargs, match):
    g = grid_of(["#.#.",
                 "?...",
                 "...."])
    with pytest.raises(NoPathError, match=match):
        plan(g, start, (0.35, 0.05), resolution=0.1, origin=(0, 0, 0), **kwargs)


@pytest.mark.parametrize("planner", ["astar", "rrtconnect"])
def test_plan_unreachable_goal(planner):
    with pytest.raises(NoPathError, match="not reachable from start .* different connected components"):
        plan(two_rooms(), (0.25, 0.25), (3.75, 2.75), resolution=0.1, origin=(0, 0), planner=planner,
             seed=0, time_limit=0.1)


def test_plan_rejects_bad_usage():
    g = np.zeros((3, 3), np.int8)
    with pytest.raises(UsageError, match="planner"):
        plan(g, (0, 0), (0.1, 0.1), resolution=0.1, origin=(0, 0), planner="dijkstra")
    with pytest.raises(UsageError, match="robot_radius"):
        plan(g, (0, 0), (0.1, 0.1), resolution=0.1, origin=(0, 0), robot_radius=-1)
    with pytest.raises(UsageError, match="start"):
        plan(g, (float("nan"), 0), (0.1, 0.1), resolution=0.1, origin=(0, 0))


# --------------------------------------------------------------------------- check_navigability
def test_check_two_rooms_with_a_wall():
    g = two_rooms(30, 40)
    report = check_navigability(g, resolution=0.1, origin=(5.0, 7.0, 0.0), pairs=4, seed=1)
    assert report.ok, report.summary()
    assert report.component_sizes.tolist() == [600, 570]
    kinds = [p.kind for p in report.pairs]
    assert kinds.count("connected") == 4 and kinds.count("disconnected") == 4
    for p in report.pairs:
        if p.kind == "disconnected":
            assert p.length_m == {"astar": None, "rrtconnect": None}
        else:
            assert p.length_m["rrtconnect"] <= 1.5 * p.length_m["astar"] + 1e-9
    text = report.summary()
    assert "2 component(s)" in text and "result: OK" in text
    assert "disconnected pairs (different components): 4/4 ok" in text
    assert report.free_share == pytest.approx(1 - 30 / 1200)
    assert report.occupied_share == pytest.approx(30 / 1200) and report.unknown_share == 0


def test_check_is_deterministic_for_a_seed():
    g = two_rooms(30, 40, gap=(5, 8))
    a = check_navigability(g, resolution=0.1, origin=(0, 0), pairs=3, seed=5)
    b = check_navigability(g, resolution=0.1, origin=(0, 0), pairs=3, seed=5)
    c = check_navigability(g, resolution=0.1, origin=(0, 0), pairs=3, seed=6)
    assert [(p.start_cell, p.goal_cell, p.length_m) for p in a.pairs] == \
           [(p.start_cell, p.goal_cell, p.length_m) for p in b.pairs]
    assert [p.start_cell for p in a.pairs] != [p.start_cell for p in c.pairs]
    assert a.ok and len(a.component_sizes) == 1


def test_check_reports_failures():
    full = np.full((5, 5), O, np.int8)
    report = check_navigability(full, resolution=0.1, origin=(0, 0))
    assert not report.ok and "no free cell" in report.failures[0]
    assert "FAIL: no free cell" in report.summary() and "result: FAILED" in report.summary()
    narrow = two_rooms(30, 40, gap=(14, 16))  # a 2-cell door: closed by a 0.1 m radius
    assert check_navigability(narrow, resolution=0.1, origin=(0, 0), pairs=1).ok
    closed = check_navigability(narrow, resolution=0.1, origin=(0, 0), pairs=1, robot_radius=0.1)
    assert closed.ok and len(closed.component_sizes) == 2


def test_check_flags_a_planner_that_finds_no_path(monkeypatch):
    import vinemap.planning.check as plan_module  # where the check looks ompl_path up

    def failing(*args, **kwargs):
        raise NoPathError("stub planner gave up")

    monkeypatch.setattr(plan_module, "ompl_path", failing)
    report = check_navigability(np.zeros((10, 10), np.int8), resolution=0.1, origin=(0, 0), pairs=2, attempts=2)
    assert not report.ok and len(report.failures) == 2
    assert "rrtconnect found no path in 2 run(s) of 1 s: stub planner gave up" in report.failures[0]


def test_check_flags_an_overlong_ompl_path(monkeypatch):
    import vinemap.plan as plan_module
    import vinemap.planning.check as check_module  # where the check looks ompl_path up

    real = plan_module.ompl_path

    def detour(*args, **kwargs):
        path, stats = real(*args, **kwargs)
        return path, plan_module.OmplStats(stats.planner, 10 * stats.length_cells + 10, stats.time_s,
                                           stats.n_states, stats.status)

    monkeypatch.setattr(check_module, "ompl_path", detour)
    report = check_navigability(np.zeros((10, 10), np.int8), resolution=0.1, origin=(0, 0), pairs=1, attempts=3)
    assert not report.ok
    assert "(best of 3 run(s) of 1 s) is longer than 1.5 x the A* path" in report.failures[0]


@pytest.mark.parametrize("kwargs, match", [
    ({"planners": ("rrtconnect",)}, "astar"),
    ({"planners": ("astar", "rrt")}, "planner"),
    ({"planners": ("astar", "astar")}, "twice"),
    ({"pairs": -1}, "pairs"),
    ({"attempts": 0}, "attempts"),
    ({"length_factor": 0.9}, "length_factor"),
    ({"time_limit": -1}, "time_limit"),
])
def test_check_rejects_bad_options(kwargs, match):
    with pytest.raises(UsageError, match=match):
        check_navigability(np.zeros((4, 4), np.int8), resolution=0.1, origin=(0, 0), **kwargs)


# --------------------------------------------------------------------------- the compiled A* kernel
def test_compiled_astar_matches_the_python_search_exactly():
    """Same cells expanded, same path, on random grids of every density (the plain search is the reference)."""
    from vinemap.planning.search import GridGraph as _GridGraph

    rng = np.random.default_rng(7)
    queries = 0
    for _ in range(150):
        h, w = (int(v) for v in rng.integers(1, 35, 2))
        free = rng.random((h, w)) > rng.uniform(0.0, 0.55)
        cells = np.argwhere(free)
        if len(cells) < 2:
            continue
        graph = _GridGraph(free)
        for a, b in rng.integers(len(cells), size=(4, 2)):
            s, g = tuple(int(v) for v in cells[a]), tuple(int(v) for v in cells[b])
            assert graph.search(s, g) == graph.search_python(s, g), (h, w, s, g)
            queries += 1
    assert queries > 400


def test_compiled_cost_comparison_is_exact_near_sqrt2():
    """a1 + b1 sqrt2 < a2 + b2 sqrt2 decided exactly, also for the convergents of sqrt2 (99/70, 577/408)."""
    from decimal import Decimal, getcontext

    from vinemap._astar import _less

    getcontext().prec = 60
    r2 = Decimal(2).sqrt()
    cases = [(0, 70, 99, 0), (99, 0, 0, 70), (0, 408, 577, 0), (577, 0, 0, 408), (0, 239, 338, 0),
             (3, 2, 3, 2), (10**7, 0, 0, 7071068), (0, 7071068, 10**7, 0)]
    rng = np.random.default_rng(1)
    cases += [tuple(int(v) for v in rng.integers(0, 10**6, 4)) for _ in range(2000)]
    for a1, b1, a2, b2 in cases:
        assert _less(a1, b1, a2, b2) == (a1 + b1 * r2 < a2 + b2 * r2), (a1, b1, a2, b2)


def test_check_reports_progress_per_query():
    grid = np.zeros((30, 30), np.int8)
    grid[:, 15] = 100  # two components: pairs, then cross pairs
    seen = []
    report = check_navigability(grid, resolution=0.5, origin=(0, 0), pairs=3, planners=("astar",),
                                progress=lambda done, total: seen.append((done, total)))
    assert report.ok
    assert seen == [(1, 6), (2, 6), (3, 6), (4, 6), (5, 6), (6, 6)]


@pytest.mark.parametrize("planner", ["rrtconnect", "rrtstar", "bitstar", "prmstar"])
def test_ompl_planners_leave_nothing_for_nanobind_to_report_at_exit(planner):
    """OMPL objects must all be freed before exit, or nanobind prints 'leaked instances' lines (BIT*'s
    planner data did that: its vertex count is not read)."""
    import subprocess
    import sys

    code = ("import numpy as np\nfrom vinemap.plan import ompl_path\nf = np.ones((30, 30), bool)\n"
            "f[5:25, 15] = False\n"
            f"print(ompl_path(f, (2, 2), (27, 27), planner={planner!r}, time_limit=0.2, seed=1)[1].status)\n"
            "f[:, 15] = False\n"
            f"try:\n    ompl_path(f, (2, 2), (27, 27), planner={planner!r}, time_limit=0.05, seed=1)\n"
            "except Exception as exc:\n    print(type(exc).__name__)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["Exact", "solution", "NoPathError"]
    assert "nanobind" not in r.stderr and "leaked" not in r.stderr, r.stderr[:300]


# --------------------------------------------------------------------------- the check's further requirements
def _rooms():
    """Two free rooms split by a wall: 0.5 m cells, room A x < 5 m, room B x > 5.5 m."""
    grid = np.zeros((20, 22), np.int8)
    grid[:, 10] = 100
    return grid


def test_check_runs_waypoints_corridors_and_route_on_one_inflated_map(monkeypatch):
    import vinemap.planning.check as check_module

    calls = []
    real = check_module.free_space

    def counting(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(check_module, "free_space", counting)
    import vinemap.planning.corridors as corridors_module
    import vinemap.routes as routes_module

    monkeypatch.setattr(corridors_module, "free_space", counting)
    monkeypatch.setattr(routes_module, "free_space", counting)
    corridors = [{"xy": np.array([[6.25, 1.25], [6.25, 8.75]]), "parcel": 1, "index": 0},  # in the larger room
                 {"xy": np.array([[6.25, 1.25], [1.25, 1.25]]), "parcel": 1, "index": 1}]  # through the wall
    route = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"id": 1}, "geometry": {"type": "Point", "coordinates": [6.25, 1.25]}},
        {"type": "Feature", "properties": {"id": 2}, "geometry": {"type": "Point", "coordinates": [6.25, 8.75]}},
        {"type": "Feature", "properties": {"id": 3, "startid": 1, "endid": 2, "cost": 7.5},
         "geometry": {"type": "LineString", "coordinates": [[6.25, 1.25], [6.25, 8.75]]}}]}
    report = check_navigability(_rooms(), resolution=0.5, origin=(0, 0), pairs=0, waypoints=[(6.25, 1.25),
                                (1.25, 1.25)], corridors=corridors, route=route, min_passable=0.5,
                                sources={"map": "rooms.yaml", "waypoints": "w.csv"})
    assert calls == [1]  # one inflation for every check
    assert [w["ok"] for w in report.waypoints] == [True, False]
    assert [c["passable"] for c in report.corridors] == [True, False]
    assert report.route["failures"] == [] and report.route["path"] is None
    assert report.failures == ["1 of 2 waypoints are blocked or not reachable from waypoint 1"]
    text = report.summary().splitlines()
    assert text[0] == "map: rooms.yaml" and text[-1] == "result: FAILED (1 problem(s))"
    assert "waypoints (w.csv): 1/2 free and reachable from waypoint 1" in text
    assert any(t.startswith("corridors: 1/2 passable (50.0%)") for t in text)
    assert any(t.startswith("route graph: 2 nodes, 1 edges, 1 piece(s)") for t in text)
    assert not any(t.startswith("FAIL:") for t in text)  # the pair check's failures only
    doc = report.to_dict()
    assert list(doc)[:3] == ["map", "ok", "failures"] and doc["ok"] is False
    assert doc["corridors"]["passable"] == 1 and doc["corridors"]["count"] == 2
    assert doc["waypoints"][1]["reason"].startswith("not reachable")


def test_check_without_further_requirements_reports_as_before():
    report = check_navigability(_rooms(), resolution=0.5, origin=(0, 0), pairs=1)
    assert report.waypoints is None and report.corridors is None and report.route is None
    assert report.summary().splitlines()[0].startswith("map: 22 x 20 cells")
    doc = report.to_dict()
    assert "map" not in doc and doc["waypoints"] is None and doc["corridors"] is None
    assert doc["components"]["largest_share"] == pytest.approx(report.largest_share)


@pytest.mark.parametrize("kwargs, match", [
    ({"waypoints": [(1.0, 2.0, 3.0)]}, "waypoints"),
    ({"waypoints": [(np.nan, 2.0)]}, "waypoints"),
    ({"min_largest_share": 1.5}, "min_largest_share"),
    ({"min_passable": -0.1}, "min_passable"),
    ({"corridor_factor": 0.5}, "corridor_factor"),
    ({"route": [1, 2]}, "route"),
])
def test_check_rejects_bad_further_requirements(kwargs, match):
    with pytest.raises(UsageError, match=match):
        check_navigability(_rooms(), resolution=0.5, origin=(0, 0), pairs=0, **kwargs)


def test_waypoint_check_alone():
    from vinemap.plan import waypoint_check

    out = waypoint_check(_rooms(), [(1.25, 1.25), (4.25, 8.75), (5.25, 3.0), (99, 99)], resolution=0.5,
                         origin=(0, 0))
    assert [w["ok"] for w in out] == [True, True, False, False]
    assert out[2]["reason"].startswith("blocked") and out[3]["reason"] == "outside the map"


def test_assert_navigable_runs_the_waypoint_check(tmp_path):
    from vinemap.errors import NavigabilityError
    from vinemap.io.mapfile import MapMetadata, write_map
    from vinemap.testing import assert_navigable

    write_map(_rooms(), MapMetadata("rooms.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "rooms")
    assert_navigable(tmp_path / "rooms.yaml", pairs=0, waypoints=[(1.25, 1.25), (4.25, 8.75)])
    with pytest.raises(NavigabilityError, match="waypoint 2 .* not reachable from waypoint 1"):
        assert_navigable(tmp_path / "rooms.yaml", pairs=0, waypoints=[(1.25, 1.25), (8.25, 1.25)])


# --------------------------------------------------------------------------- old homes of moved names
OLD_HOMES = {
    "vinemap.plan": ["astar_path", "astar_searcher", "cell_to_xy", "check_navigability", "CheckReport",
                     "free_components", "free_space", "ompl_path", "OmplStats", "PairCheck", "plan", "PlanResult",
                     "segment_is_free", "validate_path", "xy_to_cell", "PLANNERS", "OMPL_PLANNERS", "MAX_TIME_S"],
    "vinemap.rows": ["corridor_check", "passable", "FREE", "OCCUPIED", "UNKNOWN"],
    "vinemap.occupancy": ["FREE", "OCCUPIED", "UNKNOWN"],
    "vinemap": ["astar_path", "check_navigability", "free_space", "ompl_path", "validate_path", "corridor_check"],
}


@pytest.mark.parametrize("module", sorted(OLD_HOMES))
def test_moved_names_still_import_from_their_old_homes(module):
    import importlib

    from vinemap import grid, planning  # noqa: F401 - the new homes

    mod = importlib.import_module(module)
    for name in OLD_HOMES[module]:
        assert getattr(mod, name) is not None, (module, name)
    if module != "vinemap":
        assert set(OLD_HOMES[module]) <= set(dir(mod))
