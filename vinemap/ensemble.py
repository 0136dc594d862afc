"""The fusion stage's tree ensemble: a boosted ensemble of binary trees stored as plain arrays.

:class:`TreeEnsemble` is read from a fitted scikit-learn
``HistGradientBoostingClassifier`` and evaluated by compiled kernels (numba,
imported when first scored); nothing is unpickled.  Used by
:mod:`vinemap.traversability`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

__all__ = ["TreeEnsemble", "ARRAYS", "MAX_TREES", "MAX_NODES", "MAX_DEPTH"]

#: the arrays of a :class:`TreeEnsemble`, in a model file's order
ARRAYS = ("feature", "threshold", "left", "right", "value", "roots")


@dataclass(frozen=True)
class TreeEnsemble:
    """A boosted ensemble of binary trees as arrays: the raw score is ``baseline + sum of leaf values``.

    Node ``i`` of the flat arrays goes to ``left[i]`` when ``x[feature[i]] <=
    threshold[i]``, else ``right[i]``; a leaf has ``feature == -1`` and its
    ``value``.  ``roots`` holds each tree's root node.
    """

    feature: np.ndarray  # (N,) int32
    threshold: np.ndarray  # (N,) float64
    left: np.ndarray  # (N,) int32
    right: np.ndarray  # (N,) int32
    value: np.ndarray  # (N,) float64
    roots: np.ndarray  # (T,) int32
    baseline: float

    @classmethod
    def from_sklearn(cls, clf) -> "TreeEnsemble":
        """From a fitted binary :class:`sklearn.ensemble.HistGradientBoostingClassifier` (numeric features)."""
        feats, thr, lefts, rights, vals, roots = [], [], [], [], [], []
        n = 0
        for (pred,) in clf._predictors:
            nodes = pred.nodes
            if np.any(nodes["is_categorical"]):
                raise ValueError("categorical splits are not supported")
            roots.append(n)
            leaf = nodes["is_leaf"].astype(bool)
            feats.append(np.where(leaf, -1, nodes["feature_idx"]).astype(np.int32))
            thr.append(nodes["num_threshold"].astype(np.float64))
            lefts.append(np.where(leaf, -1, nodes["left"].astype(np.int64) + n).astype(np.int32))
            rights.append(np.where(leaf, -1, nodes["right"].astype(np.int64) + n).astype(np.int32))
            vals.append(nodes["value"].astype(np.float64))
            n += len(nodes)
        return cls(np.concatenate(feats), np.concatenate(thr), np.concatenate(lefts), np.concatenate(rights),
                   np.concatenate(vals), np.asarray(roots, np.int32),
                   float(np.ravel(clf._baseline_prediction)[0]))

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in ARRAYS}

    def validate(self, n_features: int) -> None:
        """Raise ValueError unless every tree is well formed (children inside, no cycles, features in range)."""
        N = self.feature.shape[0]
        for k in ARRAYS:
            a = getattr(self, k)
            if a.ndim != 1:
                raise ValueError(f"{k} should be 1-D")
        if not (self.threshold.shape[0] == self.left.shape[0] == self.right.shape[0] == self.value.shape[0] == N):
            raise ValueError("node arrays differ in length")
        if not np.all(np.isfinite(self.threshold)) or not np.all(np.isfinite(self.value)):
            raise ValueError("non-finite threshold or leaf value")
        inner = self.feature >= 0
        if np.any(self.feature[inner] >= n_features) or np.any(self.feature < -1):
            raise ValueError(f"split feature outside 0..{n_features - 1}")
        idx = np.arange(N)
        for child in (self.left, self.right):
            # children come after their parent: every path ends, no cycle
            if np.any((child[inner] <= idx[inner]) | (child[inner] >= N)):
                raise ValueError("a child node index is not after its parent or is out of range")
        if self.roots.size == 0 or np.any((self.roots < 0) | (self.roots >= N)):
            raise ValueError("tree roots out of range")
        if self.roots.size > MAX_TREES or N > MAX_NODES:
            raise ValueError(f"{self.roots.size} trees / {N} nodes, over the limits of {MAX_TREES} / {MAX_NODES}")
        # depth of every node, in one forward pass (children come after their parents)
        depth = np.zeros(N, np.int64)
        for i in np.flatnonzero(inner):
            depth[self.left[i]] = max(depth[self.left[i]], depth[i] + 1)
            depth[self.right[i]] = max(depth[self.right[i]], depth[i] + 1)
        if depth.max() > MAX_DEPTH:
            raise ValueError(f"a tree is {int(depth.max())} levels deep, over the limit of {MAX_DEPTH}")

    def decision(self, X: np.ndarray) -> np.ndarray:
        """Raw scores of the rows of ``X`` (M, F) float32."""
        X = np.asarray(X)
        if X.ndim != 2 or X.shape[1] <= int(self.feature.max(initial=-1)):
            raise ValueError(f"X has shape {X.shape}; the trees split on feature {int(self.feature.max())}")
        if self._heap is not None:
            return self.decision_columns(np.ascontiguousarray(X.T, np.float32))
        X = np.ascontiguousarray(X, np.float32)
        kernel = _ensemble_kernel()
        from ._jit import note_compile

        note_compile("the tree-ensemble kernel", kernel)
        return kernel(X, self.feature, np.ascontiguousarray(self.threshold, np.float64), self.left,
                      self.right, self.value, self.roots, float(self.baseline))

    def decision_columns(self, XT: np.ndarray) -> np.ndarray:
        """Raw scores of the columns of ``XT`` (F, M) float32: :meth:`decision` of ``XT.T``, to the bit,
        without the (M, F) copy."""
        XT = np.ascontiguousarray(XT, np.float32)
        if XT.ndim != 2 or XT.shape[0] <= int(self.feature.max(initial=-1)):
            raise ValueError(f"X has shape {XT.shape[::-1]}; the trees split on feature {int(self.feature.max())}")
        if self._heap is None:
            return self.decision(XT.T)
        from ._jit import note_compile

        kernel = _heap_kernel()
        note_compile("the tree-ensemble kernel", kernel)
        feat, thr, val, depth = self._heap
        return kernel(XT, feat, thr, val, float(self.baseline), depth)

    def probability(self, X: np.ndarray) -> np.ndarray:
        z = self.decision(X)
        return (1.0 / (1.0 + np.exp(-z))).astype(np.float32)

    def probability_columns(self, XT: np.ndarray) -> np.ndarray:
        """:meth:`probability` of the columns of ``XT`` (F, M) float32."""
        z = self.decision_columns(XT)
        return (1.0 / (1.0 + np.exp(-z))).astype(np.float32)

    @cached_property
    def _heap(self):
        """The trees as complete binary trees of one depth D in heap order, for the level-by-level kernel:
        (feature (T, 2^D - 1) int32, threshold (T, 2^D - 1) float32, leaf value (T, 2^D) float64, D), or None
        when that would be large (deep trees: the node-by-node kernel then serves).

        A leaf above depth D is copied to every leaf below it, so the split nodes put in its place (feature
        0) lead to it whichever way they go.  Each float64 threshold t becomes the largest float32 t32 <= t:
        for a float32 x, ``x <= t`` exactly when ``x <= t32`` (NaN: neither), so every cell reaches the same
        leaf as with the flat arrays, and the leaf values are summed in the same order, to the same bits.
        """
        T = len(self.roots)
        depth = np.zeros(len(self.feature), np.int64)
        order = [int(r) for r in self.roots]
        D = 0
        while order:  # breadth first from the roots (validated trees: no cycles)
            nxt = []
            for n in order:
                if self.feature[n] >= 0:
                    for c in (int(self.left[n]), int(self.right[n])):
                        depth[c] = depth[n] + 1
                        nxt.append(c)
                else:
                    D = max(D, int(depth[n]))
            order = nxt
        if T == 0 or T << D > _HEAP_MAX_LEAVES:
            return None
        with np.errstate(over="ignore"):
            t32 = np.asarray(self.threshold, np.float64).astype(np.float32)
        up = t32.astype(np.float64) > self.threshold
        t32[up] = np.nextafter(t32[up], np.float32(-np.inf))
        ni = (1 << D) - 1
        feat = np.zeros((T, max(ni, 1)), np.int32)
        thr = np.zeros((T, max(ni, 1)), np.float32)
        val = np.zeros((T, 1 << D), np.float64)
        for t, r in enumerate(self.roots):
            stack = [(int(r), 0, 0)]  # (node, heap index, depth)
            while stack:
                n, j, d = stack.pop()
                if self.feature[n] < 0:
                    first = (j + 1 << (D - d)) - 1  # the leftmost heap leaf below j
                    val[t, first - ni:first - ni + (1 << (D - d))] = self.value[n]
                else:
                    feat[t, j], thr[t, j] = self.feature[n], t32[n]
                    stack += [(int(self.left[n]), 2 * j + 1, d + 1), (int(self.right[n]), 2 * j + 2, d + 1)]
        return feat, thr, val, D


_KERNEL = None
#: limits a model file must respect (the shipped stage: 50 trees, 3034 nodes, depth 6)
MAX_TREES, MAX_NODES, MAX_DEPTH = 10_000, 2_000_000, 64


#: the level-by-level kernel serves ensembles of at most this many leaves once padded to one depth
#: (T trees x 2^D: 16 MB of leaf values); deeper ones take the node-by-node kernel
_HEAP_MAX_LEAVES = 1 << 21
_HEAP_KERNEL = None


def _heap_kernel():
    """Trees of one depth in heap order, scored level by level over blocks of 256 cells: at each level the
    block's cells step down together (no loop exit to mispredict, one short gather each), and each cell's
    score is the baseline plus its leaves in tree order (the sums of the node-by-node kernel, to the bit)."""
    global _HEAP_KERNEL
    if _HEAP_KERNEL is None:
        import numba

        @numba.njit(parallel=True, cache=True, nogil=True)
        def heap_kernel(XT, feat, thr, val, baseline, depth):  # pragma: no cover - compiled
            M = XT.shape[1]
            T = feat.shape[0]
            ni = (1 << depth) - 1
            B = 256
            out = np.empty(M, np.float64)
            for b in numba.prange((M + B - 1) // B):
                i0 = b * B
                m = min(M, i0 + B) - i0
                acc = np.full(m, baseline)
                idx = np.empty(m, np.int64)
                for t in range(T):
                    idx[:] = 0
                    for _ in range(depth):
                        for k in range(m):
                            j = idx[k]
                            idx[k] = 2 * j + 1 + (not XT[feat[t, j], i0 + k] <= thr[t, j])
                    for k in range(m):
                        acc[k] += val[t, idx[k] - ni]
                out[i0:i0 + m] = acc
            return out

        _HEAP_KERNEL = heap_kernel
    return _HEAP_KERNEL


def _ensemble_kernel():
    global _KERNEL
    if _KERNEL is None:
        import numba

        @numba.njit(parallel=True, cache=True, nogil=True)
        def kernel(X, feature, threshold, left, right, value, roots, baseline):  # pragma: no cover - compiled
            M = X.shape[0]
            out = np.empty(M, np.float64)
            for i in numba.prange(M):
                s = baseline
                for r in roots:
                    n = r
                    while feature[n] >= 0:
                        if X[i, feature[n]] <= threshold[n]:
                            n = left[n]
                        else:
                            n = right[n]
                    s += value[n]
                out[i] = s
            return out

        _KERNEL = kernel
    return _KERNEL
