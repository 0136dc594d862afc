"""Compiled grid A*: the same search as :class:`vinemap.planning.search.GridGraph`, exact costs, in numba.

A path's cost is ``a + b * sqrt(2)`` for ``a`` straight and ``b`` diagonal
steps; it is kept as the integer pair ``(a, b)`` and two costs are compared
exactly: ``a1 + b1 sqrt2 < a2 + b2 sqrt2`` iff ``da < db sqrt2`` with
``da = a1 - a2``, ``db = b2 - b1``, decided by signs and by ``da**2`` against
``2 db**2`` (exact in int64 for grids of up to 10**9 cells).  The octile
heuristic is a pair too, so ``f = g + h`` is exact, and the heap orders
entries by ``(f, h, flat index)`` as the Python search does: both expand the
same cells in the same order and return the same path.

The heap is binary with lazy deletion (a cell may be pushed again with a
lower cost; stale entries are skipped when popped); it grows by doubling.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True)
def _less(a1, b1, a2, b2):  # pragma: no cover - compiled
    """Exactly a1 + b1 sqrt2 < a2 + b2 sqrt2 for integers."""
    da = a1 - a2
    db = b2 - b1
    if db >= 0:
        return da < 0 or da * da < 2 * db * db
    return da < 0 and da * da > 2 * db * db


@numba.njit(cache=True)
def _before(H, i, j):  # heap entry i before entry j: (f, h, index)
    fa_i, fb_i = H[i, 0] + H[i, 2], H[i, 1] + H[i, 3]
    fa_j, fb_j = H[j, 0] + H[j, 2], H[j, 1] + H[j, 3]
    if _less(fa_i, fb_i, fa_j, fb_j):
        return True
    if _less(fa_j, fb_j, fa_i, fb_i):
        return False
    if _less(H[i, 2], H[i, 3], H[j, 2], H[j, 3]):
        return True
    if _less(H[j, 2], H[j, 3], H[i, 2], H[i, 3]):
        return False
    return H[i, 4] < H[j, 4]

@numba.njit(cache=True, nogil=True)
def _search(masks, offsets, diagonal, w, s, t, parent, ga, gb, seen, closed, stamp):  # pragma: no cover
    # seen[j] == stamp: ga/gb/parent of j hold this query's values; closed[j] == stamp: j is expanded
    tr, tc = t // w, t % w
    cap = 1024
    H = np.empty((cap, 5), np.int64)  # g_a, g_b, h_a, h_b, cell
    size = 0
    ga[s] = 0
    gb[s] = 0
    seen[s] = stamp
    r, c = s // w, s % w
    dr, dc = abs(r - tr), abs(c - tc)
    lo = min(dr, dc)
    H[0, 0], H[0, 1], H[0, 2], H[0, 3], H[0, 4] = 0, 0, max(dr, dc) - lo, lo, s
    size = 1
    expanded = 0
    found = False
    while size > 0:
        i = H[0, 4]
        iga, igb = H[0, 0], H[0, 1]
        # pop: last entry to the root, sift down
        size -= 1
        if size > 0:
            for q in range(5):
                H[0, q] = H[size, q]
            k = 0
            while True:
                a = 2 * k + 1
                if a >= size:
                    break
                b = a + 1
                m = b if b < size and _before(H, b, a) else a
                if _before(H, m, k):
                    for q in range(5):
                        H[k, q], H[m, q] = H[m, q], H[k, q]
                    k = m
                else:
                    break
        if closed[i] == stamp:
            continue
        if i == t:
            found = True
            break
        closed[i] = stamp
        expanded += 1
        mask = masks[i]
        for bit in range(8):
            if not (mask >> bit) & 1:
                continue
            j = i + offsets[bit]
            if closed[j] == stamp:
                continue
            na = iga + (0 if diagonal[bit] else 1)
            nb = igb + (1 if diagonal[bit] else 0)
            if seen[j] == stamp and not _less(na, nb, ga[j], gb[j]):
                continue
            seen[j] = stamp
            ga[j] = na
            gb[j] = nb
            parent[j] = i
            if size == cap:
                cap *= 2
                H2 = np.empty((cap, 5), np.int64)
                H2[:size] = H[:size]
                H = H2
            r, c = j // w, j % w
            dr, dc = abs(r - tr), abs(c - tc)
            lo = min(dr, dc)
            H[size, 0], H[size, 1], H[size, 2], H[size, 3], H[size, 4] = na, nb, max(dr, dc) - lo, lo, j
            k = size
            size += 1
            while k > 0:  # sift up
                p = (k - 1) // 2
                if _before(H, k, p):
                    for q in range(5):
                        H[k, q], H[p, q] = H[p, q], H[k, q]
                    k = p
                else:
                    break
    return found, expanded



class Workspace:
    """Per-graph buffers of the compiled search, reused by every query (stamped, never cleared)."""

    def __init__(self, n: int):
        self.parent = np.empty(n, np.int64)
        self.ga = np.empty(n, np.int64)
        self.gb = np.empty(n, np.int64)
        self.seen = np.zeros(n, np.int32)
        self.closed = np.zeros(n, np.int32)
        self.stamp = 0

    def next_stamp(self) -> int:
        self.stamp += 1
        if self.stamp >= 2**31 - 1:  # pragma: no cover - two billion queries on one graph
            self.seen[:] = 0
            self.closed[:] = 0
            self.stamp = 1
        return self.stamp


def compiled_search(masks: np.ndarray, shape: tuple[int, int], start: tuple[int, int], goal: tuple[int, int],
                    moves, work: Workspace | None = None) -> tuple[list | None, int]:
    """A* on flat move masks (``vinemap.planning.search._move_masks``); returns (flat path list or None, n_expanded)."""
    h, w = shape
    s = start[0] * w + start[1]
    t = goal[0] * w + goal[1]
    if s == t:
        return [s], 0
    offsets = np.array([dr * w + dc for dr, dc, _ in moves], np.int64)
    diagonal = np.array([bool(dr and dc) for dr, dc, _ in moves], np.bool_)
    work = work or Workspace(h * w)
    from ._jit import note_compile

    note_compile("the A* kernel", _search, _before, _less)
    found, expanded = _search(masks, offsets, diagonal, w, s, t, work.parent, work.ga, work.gb, work.seen,
                              work.closed, work.next_stamp())
    if not found:
        return None, int(expanded)
    parent = work.parent
    path = [t]
    while path[-1] != s:
        path.append(int(parent[path[-1]]))
    path.reverse()
    return path, int(expanded)
