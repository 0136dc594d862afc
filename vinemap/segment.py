"""Dense per-pixel segmentation: image + model -> class probability maps.

The fast path (:func:`decision_maps`) evaluates the exact RBF SVM at every
pixel without forming any histogram (see :mod:`vinemap._dense`): for each
window size ``w`` and support vector ``s``

    h . s = (1/n) * box-sum over the window of s[bin(pixel)]
    ||h - s||^2 = ||h||^2 - 2 h . s + ||s||^2

where ``||h||^2`` is kept exactly while the window slides.  One kernel pass
per block of support vectors keeps the running sums, evaluates ``exp`` (a
vectorised float32 range reduction + polynomial, relative error ~1e-7) and the
weighted sum over support vectors pixel by pixel, so no per-pixel histogram or
kernel matrix is ever stored: memory is the image, its bin map and the output.
The image is split between ``n_jobs`` threads (the kernels release the GIL).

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
    """Decision values for rows [r_start, r_stop) added into out[:, r_start:r_stop]."""
    svm = model.svm
    n_bins = model.n_bins
    W = bins.shape[2]
    sv = svm.support_vectors
    gamma = svm.gamma
    wins = np.asarray(model.windows, np.int64)
    # -gamma ||h||^2 of every window, exact
    nh2 = np.zeros((r_stop - r_start, W), np.float64)
    tmp = np.empty_like(nh2)
    for w in model.windows:
        _dense.window_sqnorms(bins_t, n_bins, r_start, r_stop, int(w), tmp)
        nh2 += tmp
    base = (-gamma * nh2).astype(np.float32)
    for j0 in range(0, sv.shape[0], SV_BLOCK):
        block = sv[j0:j0 + SV_BLOCK]
        k = block.shape[0]
        # tables[w][bin, j] = s_j's entry for that bin in window w's histogram
        tables = np.ascontiguousarray(block.reshape(k, len(wins), n_bins).transpose(1, 2, 0), dtype=np.float32)
        V = np.zeros((len(wins), W, k), np.float32)
        for i, w in enumerate(wins):
            _dense.init_vertical(bins, tables[i], r_start, int(w), V[i])
        offset = (-gamma * (block * block).sum(1)).astype(np.float32)
        dual = np.ascontiguousarray(svm.dual_coef[:, j0:j0 + k], dtype=np.float32)
        for r0 in range(r_start, r_stop, band_rows):
            r1 = min(r_stop, r0 + band_rows)
            _dense.rbf_band(bins, tables, wins, r0, r1, 2.0 * gamma, V, base[r0 - r_start:r1 - r_start], offset,
                            dual, out[:, r0:r1])
            if progress is not None:
                progress(r1 - r0)


def decision_maps(image: np.ndarray, model: SegmentationModel, *, n_jobs: int = 2,
                  band_rows: int = 16, bins: np.ndarray | None = None,
                  progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Exact SVM decision values at every pixel (fast path).

    Parameters
    ----------
    image : (M, N, 3) uint8 array
    model : SegmentationModel
    n_jobs : int
        Threads (row ranges processed in parallel).
    band_rows : int
        Rows per kernel call (progress granularity); the working memory per
        thread is a few rows of running sums, whatever the image size.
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
