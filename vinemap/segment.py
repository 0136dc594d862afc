"""Dense per-pixel segmentation: image + model -> class probability maps.

The fast path (:func:`decision_maps`) evaluates the exact RBF SVM at every
pixel without forming any histogram (see :mod:`vinemap._dense`): for each
window size ``w`` and support vector ``s``

    h . s = (1/n) * box-sum over the window of s[bin(pixel)]
    ||h - s||^2 = ||h||^2 - 2 h . s + ||s||^2

where ``||h||^2`` is kept exactly while the window slides.  Rows are processed
in bands with a reused buffer (``band_bytes``), support vectors in blocks, and
the image is split between ``n_jobs`` threads (the kernels release the GIL;
``exp`` and the final matrix product run in NumPy).

:func:`decision_maps_reference` is the plain implementation (explicit
histograms per pixel, scikit-learn's ``rbf_kernel``) used by the tests and the
benchmark.
"""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from . import _dense
from .descriptors import dense_histograms, pixel_bins
from .model import SegmentationModel, sigmoid_probabilities

__all__ = [
    "Segmentation",
    "image_bins",
    "decision_maps",
    "decision_maps_reference",
    "segment_image",
    "probabilities_from_decisions",
]

SV_BLOCK = 256  # support vectors per kernel pass


@dataclass(frozen=True)
class Segmentation:
    """Result of dense segmentation.

    Attributes
    ----------
    probabilities : (K, M, N) float32
        Per-class probability, classes in ``classes`` order; NaN where invalid.
    classes : tuple of str
    valid : (M, N) bool
        Pixels that were classified (False for no-data).
    """

    probabilities: np.ndarray
    classes: tuple[str, ...]
    valid: np.ndarray

    @property
    def vineyard(self) -> np.ndarray:
        """(M, N) vineyard probability."""
        return self.probabilities[self.classes.index("vineyard")]

    @property
    def labels(self) -> np.ndarray:
        """(M, N) uint8 most probable class index (255 where invalid)."""
        lab = np.argmax(np.nan_to_num(self.probabilities, nan=-1.0), axis=0).astype(np.uint8)
        lab[~self.valid] = 255
        return lab

    @property
    def confidence(self) -> np.ndarray:
        """(M, N) probability of the most probable class."""
        return np.nanmax(self.probabilities, axis=0) if self.valid.any() else np.zeros(self.valid.shape, np.float32)


def image_bins(image: np.ndarray, descriptor: str) -> np.ndarray:
    """:func:`~vinemap.descriptors.pixel_bins` of the whole tile.

    scikit-image's LBP is not translation-exact (its bilinear weights are
    computed from absolute pixel coordinates, so near-ties can flip with the
    position of a crop), so codes are computed on the whole tile at once.
    """
    return pixel_bins(image, descriptor)


def _rows_decisions(bins, bins_t, model: SegmentationModel, r_start, r_stop, band_rows, out, progress=None):
    """Decision values for rows [r_start, r_stop) into out[:, r_start:r_stop]."""
    svm = model.svm
    n_bins = model.n_bins
    W = bins.shape[2]
    sv = svm.support_vectors
    gamma = svm.gamma
    S = sv.shape[0]
    n_win = len(model.windows)
    # squared norms of the window histograms, exact
    nh2 = np.zeros((r_stop - r_start, W), np.float64)
    tmp = np.empty_like(nh2)
    for w in model.windows:
        _dense.window_sqnorms(bins_t, n_bins, r_start, r_stop, int(w), tmp)
        nh2 += tmp
    nh2 *= -gamma
    with threadpool_limits(1):
        for j0 in range(0, S, SV_BLOCK):
            j1 = min(S, j0 + SV_BLOCK)
            k = j1 - j0
            block = sv[j0:j1]
            ns = (block * block).sum(1)
            tables = [np.ascontiguousarray(block[:, i * n_bins:(i + 1) * n_bins].T, dtype=np.float32)
                      for i in range(n_win)]
            Vs = [np.zeros((W, k), np.float32) for _ in range(n_win)]
            for i, w in enumerate(model.windows):
                _dense.init_vertical(bins, tables[i], r_start, int(w), Vs[i])
            buf = np.empty((band_rows, W, k), np.float32)
            offset = (-gamma * ns).astype(np.float32)
            for r0 in range(r_start, r_stop, band_rows):
                r1 = min(r_stop, r0 + band_rows)
                b = buf[: r1 - r0]
                base = nh2[r0 - r_start:r1 - r_start]
                for i, w in enumerate(model.windows):
                    _dense.accumulate_dots(bins, tables[i], r0, r1, int(w), 2.0 * gamma, Vs[i], b,
                                           base, offset, i == 0, i == n_win - 1)
                np.exp(b, out=b)
                dec = b.reshape(-1, k) @ svm.dual_coef[:, j0:j1].T.astype(np.float32)
                out[:, r0:r1] += dec.T.reshape(-1, r1 - r0, W)
                if progress is not None:
                    progress(r1 - r0)


def decision_maps(image: np.ndarray, model: SegmentationModel, *, n_jobs: int = 2,
                  band_bytes: int = 4 << 20, bins: np.ndarray | None = None,
                  progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Exact SVM decision values at every pixel (fast path).

    Parameters
    ----------
    image : (M, N, 3) uint8 array
    model : SegmentationModel
    n_jobs : int
        Threads (row ranges processed in parallel).
    band_bytes : int
        Size of the per-thread working buffer; bounds peak memory.
    bins : (n_maps, M, N) array, optional
        Precomputed :func:`image_bins`.
    progress : callable, optional
        ``progress(done, total)`` is called (from worker threads) as rows are
        finished, ``total`` counting rows times support-vector blocks.

    Returns
    -------
    decision : (B, M, N) float32 array
        One map per binary problem (B = 1 for a 2-class model).
    """
    if bins is None:
        bins = image_bins(image, model.descriptor)
    _, H, W = bins.shape
    k = min(SV_BLOCK, model.svm.support_vectors.shape[0])
    band_rows = int(max(1, min(H, band_bytes // max(1, W * k * 4))))
    out = np.zeros((model.svm.dual_coef.shape[0], H, W), np.float32)
    out += model.svm.intercept.astype(np.float32)[:, None, None]
    n_jobs = max(1, min(n_jobs, H // 16 or 1))
    cuts = np.linspace(0, H, n_jobs + 1).astype(int)
    bins_t = np.ascontiguousarray(bins.transpose(0, 2, 1))
    tick = None
    if progress is not None:
        total = H * -(-model.svm.support_vectors.shape[0] // SV_BLOCK)
        lock = threading.Lock()
        done = [0]

        def tick(n):
            with lock:
                done[0] += n
                progress(done[0], total)
    if n_jobs == 1:
        _rows_decisions(bins, bins_t, model, 0, H, band_rows, out, tick)
    else:
        with ThreadPoolExecutor(n_jobs) as ex:
            futures = [ex.submit(_rows_decisions, bins, bins_t, model, cuts[i], cuts[i + 1], band_rows, out, tick)
                       for i in range(n_jobs)]
            for f in futures:
                f.result()
    return out


def decision_maps_reference(image: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """Plain reference: histogram per pixel, then scikit-learn's ``rbf_kernel``.

    Memory and time grow as ``M * N * n_features``: use small crops only.
    """
    from sklearn.metrics.pairwise import rbf_kernel

    bins = pixel_bins(image, model.descriptor, reference=True)
    X = dense_histograms(bins, model.windows, model.n_bins)
    H, W, D = X.shape
    svm = model.svm
    K = rbf_kernel(X.reshape(-1, D), svm.support_vectors, gamma=svm.gamma)
    dec = K @ svm.dual_coef.T + svm.intercept
    return dec.T.reshape(-1, H, W)


def probabilities_from_decisions(decision: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """(B, M, N) decisions -> (K, M, N) float32 probabilities (smoothing, sigmoid, OvR)."""
    dec = np.asarray(decision, np.float32)
    if model.smooth_sigma > 0:
        dec = np.stack([cv2.GaussianBlur(d, (0, 0), float(model.smooth_sigma), borderType=cv2.BORDER_REFLECT)
                        for d in dec])
    prob = sigmoid_probabilities(np.moveaxis(dec, 0, -1), model.svm.sigmoid, len(model.classes))
    return np.ascontiguousarray(np.moveaxis(prob, -1, 0), dtype=np.float32)


def segment_image(image: np.ndarray, model: SegmentationModel, *, valid: np.ndarray | None = None,
                  n_jobs: int = 2, progress: Callable[[int, int], None] | None = None) -> Segmentation:
    """Dense segmentation of an RGB tile.

    Parameters
    ----------
    image : (M, N, 3) uint8 array
    model : SegmentationModel
    valid : (M, N) bool array, optional
        False marks no-data pixels: they get NaN probabilities.
    n_jobs : int
    progress : callable, optional
        See :func:`decision_maps`.

    Returns
    -------
    Segmentation
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an (M, N, 3) uint8 RGB image, got {image.dtype} {image.shape}")
    w = min(model.windows)
    if image.shape[0] < w or image.shape[1] < w:
        raise ValueError(
            f"image of {image.shape[1]}x{image.shape[0]} px is smaller than the model's "
            f"{w}x{w} px descriptor window"
        )
    dec = decision_maps(image, model, n_jobs=n_jobs, progress=progress)
    prob = probabilities_from_decisions(dec, model)
    if valid is None:
        valid = np.ones(image.shape[:2], bool)
    else:
        prob[:, ~valid] = np.nan
    return Segmentation(prob, model.classes, np.asarray(valid, bool))
