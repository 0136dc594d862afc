"""Orders of corridors: open asymmetric travelling-salesman tours over corridor ends.

A tour is a list of states ``2c + d`` (corridor ``c``, direction ``d``), one per corridor; ``M[a, b]`` the cost
from the exit of state ``a`` to the entry of state ``b`` (``M[a, b] == M[b ^ 1, a ^ 1]``: the same transition
driven the other way), ``head[s]`` the cost of starting with state ``s``.  :func:`exact_order` is Held–Karp
(exact, for small groups), :func:`greedy_order` + :func:`improve` (2-opt with segment reversal and or-opt)
for larger ones; :func:`chain_order` orders whole groups the same way.
"""

from __future__ import annotations

import numpy as np

__all__ = ["tour_cost", "exact_order", "greedy_order", "improve", "chain_order", "EXACT_MAX"]

#: groups of at most this many corridors are ordered exactly (dynamic programming)
EXACT_MAX = 9


def tour_cost(tour, M, head) -> float:
    return float(head[tour[0]] + sum(M[a, b] for a, b in zip(tour[:-1], tour[1:])))


def exact_order(n: int, M: np.ndarray, head: np.ndarray) -> list:
    """Held–Karp over corridors with a direction each: the cheapest open tour (states 2c + d), exact."""
    S = 2 * n
    full = (1 << n) - 1
    INF = np.inf
    dp = np.full((1 << n, S), INF)
    back = np.full((1 << n, S), -1, np.int64)
    for s in range(S):
        dp[1 << (s // 2), s] = head[s]
    corr = np.arange(S) // 2
    for mask in range(1, 1 << n):
        row = dp[mask]
        if not np.isfinite(row).any():
            continue
        cand = row[:, None] + M  # from state j (in mask) to state k
        inmask = ((mask >> corr) & 1).astype(bool)
        cand[~inmask, :] = INF
        best = cand.min(axis=0)
        arg = cand.argmin(axis=0)
        for k in np.flatnonzero(~inmask & np.isfinite(best)):
            nm = mask | (1 << (k // 2))
            if best[k] < dp[nm, k]:
                dp[nm, k] = best[k]
                back[nm, k] = arg[k]
    last = int(np.argmin(dp[full]))
    tour, mask = [last], full
    while True:
        prev = int(back[mask, tour[-1]])
        if prev < 0:
            break
        mask ^= 1 << (tour[-1] // 2)
        tour.append(prev)
    return tour[::-1]


def greedy_order(n: int, M: np.ndarray, head: np.ndarray) -> list:
    s = int(np.argmin(head))
    tour, used = [s], {s // 2}
    while len(tour) < n:
        row = M[tour[-1]].copy()
        for c in used:
            row[2 * c:2 * c + 2] = np.inf
        nxt = int(np.argmin(row))
        tour.append(nxt)
        used.add(nxt // 2)
    return tour


def improve(tour: list, M: np.ndarray, head: np.ndarray, max_rounds: int = 50) -> list:
    """2-opt with segment reversal (each corridor in it flipped: the inner costs stay, M[a, b] = M[b^1, a^1])
    and or-opt of single corridors (flipped or not), until no move gains."""
    t = np.array(tour)
    n = len(t)
    for _ in range(max_rounds):
        gained = False
        for i in range(n):  # reverse t[i..j]
            j = np.arange(i, n)
            before = (head[t[i]] if i == 0 else M[t[i - 1], t[i]])
            after_old = np.where(j < n - 1, M[t[j], t[np.minimum(j + 1, n - 1)]], 0.0)
            new_first = t[j] ^ 1
            before_new = head[new_first] if i == 0 else M[t[i - 1], new_first]
            after_new = np.where(j < n - 1, M[t[i] ^ 1, t[np.minimum(j + 1, n - 1)]], 0.0)
            delta = before_new + after_new - before - after_old
            k = int(np.argmin(delta))
            if delta[k] < -1e-9:
                jj = int(j[k])
                t[i:jj + 1] = t[i:jj + 1][::-1] ^ 1
                gained = True
        for i in range(n):  # move corridor t[i] (maybe flipped) to another place
            s = t[i]
            if i == 0:
                removed = head[t[1]] - head[s] - M[s, t[1]]
            elif i == n - 1:
                removed = -M[t[i - 1], s]
            else:
                removed = M[t[i - 1], t[i + 1]] - M[t[i - 1], s] - M[s, t[i + 1]]
            rest = np.delete(t, i)
            best, best_tour = -1e-9, None
            for v in (s, s ^ 1):
                ins = np.empty(n)
                ins[0] = head[v] + M[v, rest[0]] - head[rest[0]]
                ins[n - 1] = M[rest[-1], v]
                ins[1:n - 1] = M[rest[:-1], v] + M[v, rest[1:]] - M[rest[:-1], rest[1:]]
                if v == s:
                    ins[i] = np.inf  # where it was
                p = int(np.argmin(ins))
                if removed + ins[p] < best:
                    best, best_tour = removed + ins[p], np.insert(rest, p, v)
            if best_tour is not None:
                t = best_tour
                gained = True
        if not gained:
            break
    return t.tolist()


def chain_order(entries: np.ndarray, exits: np.ndarray, start, first: int | None) -> list:
    """The order of groups (each an ordered tour of its own, driven as it is or backwards): a list of group
    states ``2g + d``, ``d = 1`` for the tour driven backwards.

    ``entries[g]``/``exits[g]`` are the points where group ``g``'s tour starts and ends; costs are straight-line
    distances (the transfers between groups are planned afterwards), from ``start`` to the first group; group
    ``first`` (None: any) comes first, driven as it is (its tour starts from the start already)."""
    G = len(entries)
    if G == 0:
        return []
    ent = np.empty((2 * G, 2))
    ext = np.empty((2 * G, 2))
    ent[0::2], ext[0::2] = entries, exits
    ent[1::2], ext[1::2] = exits, entries
    M = np.hypot(*(ext[:, None, :] - ent[None, :, :]).transpose(2, 0, 1))
    M[np.arange(2 * G)[:, None] // 2 == np.arange(2 * G)[None] // 2] = np.inf
    head = np.hypot(*(ent - np.asarray(start, float)).T)
    if first is not None:
        head = np.full(2 * G, 1e9)
        head[2 * first] = 0.0
    if G == 1:
        return [int(np.argmin(head))]
    if G <= EXACT_MAX:
        return exact_order(G, M, head)
    return improve(greedy_order(G, M, head), M, head)
