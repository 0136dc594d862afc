"""Compiled bounded Dijkstra on the inflated grid: the distance from one cell to every cell within a limit.

The same graph as the grid A* (:class:`vinemap.planning.search.GridGraph`): 8-connected, steps of 1 and
sqrt(2) cells, a diagonal step only where both cells beside it are free (no corner cutting).  One field from
a corridor end gives the grid distance (and a shortest path) to every other end near it, where A* would run
once per pair.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["DistanceField"]

_DR = np.array([-1, 1, 0, 0, -1, -1, 1, 1], np.int64)
_DC = np.array([0, 0, -1, 1, -1, 1, -1, 1], np.int64)
_COST = np.array([1.0, 1.0, 1.0, 1.0, math.sqrt(2), math.sqrt(2), math.sqrt(2), math.sqrt(2)])


@numba.njit(cache=True)
def _dijkstra(free, s, limit, dist, parent, dr, dc, cost):  # pragma: no cover - compiled
    h, w = free.shape
    cap = 1024
    key = np.empty(cap)
    val = np.empty(cap, np.int64)
    size = 1
    key[0] = 0.0
    val[0] = s
    dist[s] = 0.0
    while size > 0:
        d, i = key[0], val[0]
        size -= 1
        if size > 0:  # sift the last entry down from the root
            k, v = key[size], val[size]
            j = 0
            while True:
                c = 2 * j + 1
                if c >= size:
                    break
                if c + 1 < size and key[c + 1] < key[c]:
                    c += 1
                if key[c] >= k:
                    break
                key[j], val[j] = key[c], val[c]
                j = c
            key[j], val[j] = k, v
        if d > dist[i]:
            continue
        if d > limit:
            break
        r, c0 = i // w, i % w
        for m in range(8):
            nr, nc = r + dr[m], c0 + dc[m]
            if nr < 0 or nr >= h or nc < 0 or nc >= w or not free[nr, nc]:
                continue
            if m >= 4 and not (free[r, nc] and free[nr, c0]):
                continue
            nd = d + cost[m]
            ni = nr * w + nc
            if nd < dist[ni]:
                dist[ni] = nd
                parent[ni] = i
                if size == cap:
                    cap *= 2
                    key2 = np.empty(cap)
                    val2 = np.empty(cap, np.int64)
                    key2[:size] = key[:size]
                    val2[:size] = val[:size]
                    key, val = key2, val2
                j = size
                size += 1
                while j > 0:  # sift up
                    p = (j - 1) // 2
                    if key[p] <= nd:
                        break
                    key[j], val[j] = key[p], val[p]
                    j = p
                key[j], val[j] = nd, ni


class DistanceField:
    """Grid distances (in cells) from ``source`` (row, col) over ``free``, up to ``limit`` cells; the cells
    further away (or outside the window of that radius round the source) read as infinite."""

    def __init__(self, free: np.ndarray, source, limit: float):
        H, W = free.shape
        r, c = int(source[0]), int(source[1])
        m = int(math.ceil(limit)) + 1
        self.lo = np.array([max(r - m, 0), max(c - m, 0)])
        hi = (min(r + m + 1, H), min(c + m + 1, W))
        window = np.ascontiguousarray(free[self.lo[0]:hi[0], self.lo[1]:hi[1]])
        self.shape = window.shape
        n = window.size
        self.dist = np.full(n, np.inf)
        self.parent = np.full(n, -1, np.int64)
        self.source = (r, c)
        if 0 <= r < H and 0 <= c < W and free[r, c]:
            s = (r - self.lo[0]) * self.shape[1] + (c - self.lo[1])
            _dijkstra(window, s, float(limit), self.dist, self.parent, _DR, _DC, _COST)

    def _flat(self, cells) -> np.ndarray:
        cells = np.asarray(cells, np.int64).reshape(-1, 2) - self.lo
        inside = (cells >= 0).all(axis=1) & (cells[:, 0] < self.shape[0]) & (cells[:, 1] < self.shape[1])
        return np.where(inside, cells[:, 0] * self.shape[1] + cells[:, 1], -1)

    def distance(self, cells) -> np.ndarray:
        """Grid distance (cells) to each (row, col) of ``cells``; inf where not reached."""
        flat = self._flat(cells)
        out = np.full(len(flat), np.inf)
        out[flat >= 0] = self.dist[flat[flat >= 0]]
        return out

    def path(self, cell) -> np.ndarray | None:
        """(K, 2) cells of a shortest path from the source to ``cell``, or None where not reached."""
        i = int(self._flat(cell)[0])
        if i < 0 or not np.isfinite(self.dist[i]):
            return None
        out = [i]
        while self.parent[out[-1]] >= 0:
            out.append(int(self.parent[out[-1]]))
        flat = np.array(out[::-1], np.int64)
        return np.stack([flat // self.shape[1], flat % self.shape[1]], axis=1) + self.lo
