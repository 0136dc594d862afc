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
Work units of ``UNIT_ROWS`` rows are shared out between ``n_jobs`` threads
(the kernels release the GIL); where the units start is fixed by the image
rows alone, so the result does not depend on the thread count or on strips.

:func:`decision_maps_reference` is the plain implementation (explicit
histograms per pixel, scikit-learn's ``rbf_kernel``) used by the tests and the
benchmark.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from . import _dense
from .descriptors import LBP_HALO, block_descriptors, get_descriptor, pixel_bins
from .model import SegmentationModel

__all__ = [
    "Segmentation",
    "decision_maps",
    "decision_maps_reference",
    "segment_image",
    "segment_strips",
    "StripResult",
    "probabilities_from_decisions",
]

SV_BLOCK = 256  # support vectors per kernel pass (a multiple of 16)
TILE_COLS = 512  # columns per tile: the running sums of a tile stay in cache
#: rows per work unit.  The float32 running sums restart at the first row of a unit, and units
#: start at fixed image rows (see :func:`_work_units`), so results do not depend on the number
#: of threads or on the strips a raster is read in.
UNIT_ROWS = 256


def default_jobs() -> int:
    """Threads to use by default: the CPUs this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _jobs(n_jobs: int | None) -> int:
    if n_jobs is None:
        return default_jobs()
    if int(n_jobs) < 1:
        raise ValueError(f"n_jobs == {n_jobs}, must be >= 1")
    return int(n_jobs)


def _unit_floor(row: int, phase: int) -> int:
    """The last work-unit boundary at or before image row ``row`` (boundaries: ``(r + phase) % UNIT_ROWS == 0``)."""
    return max(0, (row + phase) // UNIT_ROWS * UNIT_ROWS - phase)


def _work_units(start: int, stop: int, row0: int, phase: int = 0) -> list[tuple[int, int]]:
    """Row ranges covering [start, stop) that break at the work-unit boundaries.

    Boundaries are the image rows ``r = row0 + i`` with ``(r + phase) % UNIT_ROWS == 0``.  The
    phase is the model's smoothing radius, so that a strip's decision rows, which start that many
    rows above a strip cut (a multiple of UNIT_ROWS), start at a boundary.
    """
    edges = [start]
    nxt = (start + row0 + phase) // UNIT_ROWS * UNIT_ROWS + UNIT_ROWS - phase - row0
    while nxt < stop:
        edges.append(nxt)
        nxt += UNIT_ROWS
    edges.append(stop)
    return list(zip(edges[:-1], edges[1:]))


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
        """(M, N) uint8 most probable class index (255 where invalid; ties go to the lower index)."""
        return self.labels_and_confidence()[0]

    @property
    def confidence(self) -> np.ndarray:
        """(M, N) float32 probability of the most probable class (NaN where invalid)."""
        return self.labels_and_confidence()[1]

    def labels_and_confidence(self) -> tuple[np.ndarray, np.ndarray]:
        """Both :attr:`labels` and :attr:`confidence` in one pass (a running max over the classes)."""
        p = self.probabilities
        lab = np.zeros(p.shape[1:], np.uint8)
        best = p[0].copy()
        for k in range(1, p.shape[0]):
            better = p[k] > best
            lab[better] = k
            np.maximum(best, p[k], out=best, where=better)
        lab[~self.valid] = 255
        best[~self.valid] = np.nan
        return lab, best


def _needs_clipping(model: SegmentationModel) -> bool:
    """Whether the kernel's exponent must be clipped to the float32 exp's range, for some image.

    ``gamma ||h - s||^2 <= gamma (||h|| + ||s||)^2``, and ``||h||^2 <= n_maps * n_windows`` (each
    map of a window histogram sums to 1).  Decided per model, not per image, so that the result
    of a pixel never depends on which other pixels are processed with it.
    """
    sv = model.svm.support_vectors
    h_max = np.sqrt(get_descriptor(model.descriptor).n_maps * len(model.windows))
    s_max = float(np.sqrt((sv * sv).sum(1).max())) if sv.size else 0.0
    return bool(model.svm.gamma * (h_max + s_max) ** 2 >= -_dense.EXP_MIN)


@dataclass(frozen=True)
class _SVBlock:
    """One kernel pass's support vectors, padded to whole SIMD vectors with zero-weight ones."""

    tables: np.ndarray  # (n_windows, n_bins, kp) float32: tables[w][bin, j] = s_j's entry in window w
    offset: np.ndarray  # (kp,) float32: -gamma ||s_j||^2
    dual: np.ndarray  # (B, kp) float32


def _sv_blocks(model: SegmentationModel) -> list[_SVBlock]:
    svm = model.svm
    sv, n_bins, n_win = svm.support_vectors, model.n_bins, len(model.windows)
    blocks = []
    for j0 in range(0, sv.shape[0], SV_BLOCK):
        block = sv[j0:j0 + SV_BLOCK]
        k = block.shape[0]
        kp = -(-k // 16) * 16  # no scalar loop tails
        tables = np.zeros((n_win, n_bins, kp), np.float32)
        tables[:, :, :k] = block.reshape(k, n_win, n_bins).transpose(1, 2, 0)
        offset = np.zeros(kp, np.float32)
        offset[:k] = -svm.gamma * (block * block).sum(1)
        dual = np.zeros((svm.dual_coef.shape[0], kp), np.float32)
        dual[:, :k] = svm.dual_coef[:, j0:j0 + k]
        blocks.append(_SVBlock(tables, offset, dual))
    return blocks


def _rows_decisions(bins, model: SegmentationModel, blocks: list[_SVBlock], clip: bool, r_start, r_stop, c0, c1,
                    band_rows, out, out_row0, progress=None):
    """Decision values of bins rows [r_start, r_stop), columns [c0, c1), added into out rows
    [r_start - out_row0, ...): one work unit.

    The column range is a tile of at most ``TILE_COLS`` columns (read with
    half a window of context on each side), so its running sums stay in cache.
    """
    n_bins = model.n_bins
    W = bins.shape[2]
    gamma = model.svm.gamma
    wins = np.asarray(model.windows, np.int64)
    lo = int(wins.max()) // 2
    hi = int(wins.max()) - lo - 1
    n_rows = r_stop - r_start
    # only the rows this range's windows read: the cut edges are never reached by a window, so
    # clipping at the array edges still happens only at the image's own edges
    s0, s1 = max(0, r_start - lo), min(bins.shape[1], r_stop + hi)
    r_start, r_stop, out_row0 = r_start - s0, r_stop - s0, out_row0 - s0
    h0, h1 = max(0, c0 - lo), min(W, c1 + hi)
    tile = np.ascontiguousarray(bins[:, s0:s1, h0:h1])
    Wt = h1 - h0
    # -gamma ||h||^2 of every window, exact
    nh2 = np.zeros((n_rows, Wt), np.float64)
    tmp = np.empty_like(nh2)
    for w in model.windows:
        col, counts = _dense.sqnorm_work(Wt, n_bins, int(w), tile.shape[0])
        _dense.window_sqnorms(tile, n_bins, r_start, r_stop, int(w), tmp, col, counts)
        nh2 += tmp
    base = (-gamma * nh2).astype(np.float32)
    acc = np.zeros((out.shape[0], min(band_rows, n_rows), Wt), np.float32)
    for blk in blocks:
        V = np.zeros((len(wins), Wt, blk.tables.shape[2]), np.float32)
        for i, w in enumerate(wins):
            _dense.init_vertical(tile, blk.tables[i], r_start, int(w), V[i])
        for r0 in range(r_start, r_stop, band_rows):
            r1 = min(r_stop, r0 + band_rows)
            a = acc[:, :r1 - r0]
            a[...] = 0.0
            _dense.rbf_band(tile, blk.tables, wins, r0, r1, 2.0 * gamma, V, base[r0 - r_start:r1 - r_start],
                            blk.offset, blk.dual, a, clip)
            out[:, r0 - out_row0:r1 - out_row0, c0:c1] += a[:, :, c0 - h0:c1 - h0]
            if progress is not None:
                progress((r1 - r0) * (c1 - c0))


def _tile_bounds(W: int, col0: int) -> list[tuple[int, int]]:
    """Column tiles (start, stop) of a ``W``-column array whose first column is image column ``col0``:
    they break where the image column is a multiple of ``TILE_COLS``."""
    first = (-col0) % TILE_COLS
    starts = [0] + list(range(first or TILE_COLS, W, TILE_COLS))
    return list(zip(starts, starts[1:] + [W]))


def decision_maps(image: np.ndarray, model: SegmentationModel, *, n_jobs: int | None = None,
                  band_rows: int = 16, bins: np.ndarray | None = None, rows: tuple[int, int] | None = None,
                  row0: int = 0, col0: int = 0, progress: Callable[[int, int], None] | None = None) -> np.ndarray:
    """Exact SVM decision values at every pixel (fast path).

    Parameters
    ----------
    image : (M, N, 3) uint8 array
    model : SegmentationModel
    n_jobs : int, optional
        Threads (work units of ``UNIT_ROWS`` rows processed in parallel);
        default: every CPU this process may use.  The result does not depend
        on it.
    band_rows : int
        Rows per kernel call (progress granularity); the working memory per
        thread is a few rows of running sums, whatever the image size.
    bins : (n_maps, M, N) array, optional
        Precomputed :func:`~vinemap.descriptors.pixel_bins`.
    rows : (start, stop), optional
        Only these rows of ``bins`` (the others serve as context: a strip with
        its halo).
    row0 : int
        Row of the whole image where ``bins`` starts.  Work units start at
        fixed image rows (and at ``start``), so rows computed from a strip
        whose ``start`` is such a row (or the image's first) equal the whole
        image's, to the bit (see :func:`segment_strips`).
    progress : callable, optional
        ``progress(done, total)`` is called (from worker threads) as pixels are
        finished, ``total`` counting pixels times support-vector blocks.

    Returns
    -------
    decision : (B, M, N) float32 array
        One map per binary problem (B = 1 for a 2-class model); ``M`` is
        ``stop - start`` with ``rows``.
    """
    n_jobs = _jobs(n_jobs)
    if bins is None:
        bins = pixel_bins(image, model.descriptor, n_jobs=n_jobs)
    _, H, W = bins.shape
    start, stop = (0, H) if rows is None else rows
    n_rows = stop - start
    out = np.zeros((model.svm.dual_coef.shape[0], n_rows, W), np.float32)
    out += model.svm.intercept.astype(np.float32)[:, None, None]
    if n_rows <= 0 or W == 0:
        return out
    units = [(u0, u1, c0, c1)
             for u0, u1 in _work_units(start, stop, int(row0), smoothing_radius(model) % UNIT_ROWS)
             for c0, c1 in _tile_bounds(W, int(col0))]
    n_jobs = min(n_jobs, len(units))
    tick = None
    if progress is not None:
        total = n_rows * W * -(-model.svm.support_vectors.shape[0] // SV_BLOCK)
        lock = threading.Lock()
        done = [0]

        def tick(n):
            with lock:
                done[0] += n
                progress(done[0], total)
    blocks, clip = _sv_blocks(model), _needs_clipping(model)
    if n_jobs == 1:
        for u0, u1, c0, c1 in units:
            _rows_decisions(bins, model, blocks, clip, u0, u1, c0, c1, band_rows, out, start, tick)
    else:
        with ThreadPoolExecutor(n_jobs) as ex:
            futures = [ex.submit(_rows_decisions, bins, model, blocks, clip, u0, u1, c0, c1, band_rows, out, start,
                                 tick) for u0, u1, c0, c1 in units]
            for f in futures:
                f.result()
    return out


def decision_maps_reference(image: np.ndarray, model: SegmentationModel, *, chunk_rows: int = 64) -> np.ndarray:
    """Plain reference: histogram per pixel, then scikit-learn's ``rbf_kernel``.

    scikit-image's LBP, one explicit histogram per pixel
    (:func:`~vinemap.descriptors.block_descriptors`), the kernel matrix with
    the support vectors and its product with the dual coefficients, a band of
    ``chunk_rows`` rows at a time (memory ``chunk_rows * N * n_features``);
    time grows as ``M * N * n_features * n_support_vectors``.
    """
    from sklearn.metrics.pairwise import rbf_kernel

    bins = pixel_bins(image, model.descriptor, reference=True)
    _, H, W = bins.shape
    svm = model.svm
    dec = np.empty((svm.dual_coef.shape[0], H, W))
    cc = np.arange(W)
    for r0 in range(0, H, chunk_rows):
        r1 = min(H, r0 + chunk_rows)
        rr = np.repeat(np.arange(r0, r1), W)
        centres = np.stack([rr, np.tile(cc, r1 - r0)], axis=1)
        X = block_descriptors(bins, centres, model.windows, model.n_bins)
        K = rbf_kernel(X, svm.support_vectors, gamma=svm.gamma)
        dec[:, r0:r1] = (K @ svm.dual_coef.T + svm.intercept).T.reshape(-1, r1 - r0, W)
    return dec


def probabilities_from_decisions(decision: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """(B, M, N) decisions -> (K, M, N) float32 probabilities (smoothing, sigmoid, OvR)."""
    dec = np.array(decision, np.float32)  # a copy: smoothed in place
    if model.smooth_sigma > 0:
        w = _dense.gaussian_weights(float(model.smooth_sigma))
        for d in dec:
            _dense.gaussian_blur(d, w, d)
    return _probabilities(dec, model)


def _probabilities(dec: np.ndarray, model: SegmentationModel) -> np.ndarray:
    """(B, M, N) float32 decisions -> (K, M, N) float32 probabilities, the same bits on any CPU.

    :func:`~vinemap.model.sigmoid_probabilities` with the sigmoid of
    :func:`vinemap._dense.logistic` (numpy's ``tanh`` differs in the last bit
    between CPUs with other vector units).
    """
    dec = np.ascontiguousarray(dec, np.float32)
    z = np.empty_like(dec)
    for b in range(dec.shape[0]):
        a, c = model.svm.sigmoid[b]
        _dense.logistic(dec[b], float(a), float(c), z[b])
    if len(model.classes) == 2:
        return np.concatenate([np.float32(1.0) - z, z], axis=0)
    total = z[0].copy()
    for b in range(1, z.shape[0]):
        total += z[b]  # in order: the same sum on any CPU
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(total > 0, z / np.where(total > 0, total, np.float32(1.0)),
                       np.float32(1.0 / len(model.classes)))
    return np.ascontiguousarray(out, dtype=np.float32)


def segment_strips(read_rows: Callable[[int, int], tuple[np.ndarray, np.ndarray]], shape: tuple[int, int],
                   model: SegmentationModel, *, n_jobs: int | None = None, strip_rows: int = 2048,
                   progress: Callable[[int, int], None] | None = None,
                   unsmoothed: bool = False, origin: tuple[int, int] = (0, 0)) -> Iterator[StripResult]:
    """Dense segmentation of a raster read strip by strip.

    Each strip of ``strip_rows`` rows is processed with the halo its results
    depend on (the smoothing radius, the window, the LBP radius; the decision
    rows start at a work-unit boundary), so results equal whole-tile
    processing to the bit while the working memory (rows read, bin maps,
    running sums, decision maps) is bounded by the strip size: a raster larger
    than memory streams through.

    Parameters
    ----------
    read_rows : callable
        ``read_rows(r0, r1) -> (rgb (r1 - r0, N, 3) uint8, valid (r1 - r0, N) bool)``;
        called with overlapping ranges (the halos).
    shape : (M, N)
    model : SegmentationModel
    n_jobs, progress
        See :func:`decision_maps`; ``progress`` counts the whole raster.
    strip_rows : int
    unsmoothed : bool
        Also give each strip's probabilities without the model's smoothing
        (``StripResult.unsmoothed``), from the same decisions.
    origin : (row, col)
        Where the raster starts in a larger image (a block's window): LBP
        samples, work units and column tiles then fall as in that image.

    Yields
    ------
    StripResult
        ``rows`` (start, stop), ``image`` and ``valid`` of the strip, and its
        ``probabilities`` (K, rows, N) float32 (NaN where not valid).
    """
    n_jobs = _jobs(n_jobs)
    H, W = shape
    w = min(model.windows)
    if H < w or W < w:
        raise ValueError(f"image of {W}x{H} px is smaller than the model's {w}x{w} px descriptor window")
    strip_rows = max(64, int(strip_rows))
    halo_dec = smoothing_radius(model)
    lo = max(model.windows) // 2
    hi = max(model.windows) - lo - 1
    n_blocks = -(-model.svm.support_vectors.shape[0] // SV_BLOCK)
    strips = []
    for a in range(0, H, strip_rows):
        b = min(H, a + strip_rows)
        d0, d1 = max(0, a - halo_dec), min(H, b + halo_dec)  # decision rows the smoothing needs
        # ... from a work-unit boundary, as for the whole tile (of which this raster may be a window)
        d0 = max(0, _unit_floor(origin[0] + d0, halo_dec % UNIT_ROWS) - origin[0])
        strips.append((a, b, d0, d1))
    total = sum(d1 - d0 for _, _, d0, d1 in strips) * W * n_blocks
    done_before = 0
    for a, b, d0, d1 in strips:
        b0, b1 = max(0, d0 - lo), min(H, d1 + hi)  # bin rows their windows need
        i0, i1 = max(0, b0 - LBP_HALO), min(H, b1 + LBP_HALO)  # image rows their LBP codes need
        rgb, valid = read_rows(i0, i1)
        bins = pixel_bins(rgb, model.descriptor, row0=origin[0] + i0, col0=origin[1],
                          n_jobs=n_jobs)[:, b0 - i0:b1 - i0]
        report = None
        if progress is not None:
            def report(done, _total, before=done_before):
                progress(before + done, total)
        dec = decision_maps(None, model, bins=bins, rows=(d0 - b0, d1 - b0), row0=origin[0] + b0,
                            col0=origin[1], n_jobs=n_jobs, progress=report)
        prob = probabilities_from_decisions(dec, model)[:, a - d0:b - d0]
        raw = None
        if unsmoothed:
            raw = _probabilities(dec[:, a - d0:b - d0], model)
        strip_valid = np.asarray(valid[a - i0:b - i0], bool)
        if not strip_valid.all():
            prob[:, ~strip_valid] = np.nan
            if raw is not None:
                raw[:, ~strip_valid] = np.nan
        yield StripResult((a, b), rgb[a - i0:b - i0], strip_valid, np.ascontiguousarray(prob),
                          None if raw is None else np.ascontiguousarray(raw))
        done_before += (d1 - d0) * W * n_blocks


@dataclass(frozen=True)
class StripResult:
    """One strip of :func:`segment_strips`."""

    rows: tuple[int, int]
    image: np.ndarray
    valid: np.ndarray
    probabilities: np.ndarray
    unsmoothed: np.ndarray | None = None  # without the model's smoothing (segment_strips(unsmoothed=True))


def segment_image(image: np.ndarray, model: SegmentationModel, *, valid: np.ndarray | None = None,
                  n_jobs: int | None = None, progress: Callable[[int, int], None] | None = None,
                  strip_rows: int = 2048, origin: tuple[int, int] = (0, 0)) -> Segmentation:
    """Dense segmentation of an RGB tile in memory (strip by strip, see :func:`segment_strips`).

    ``image`` is read as given: for a model with a photometric reference, pass the image as the model
    reads rasters (:func:`vinemap.photometric.normalised_source`, as ``vinemap build`` and
    :func:`vinemap.pipeline.segment_tile` do).

    Parameters
    ----------
    image : (M, N, 3) uint8 array
    model : SegmentationModel
    valid : (M, N) bool array, optional
        False marks no-data pixels: they get NaN probabilities.
    n_jobs : int, optional
    progress : callable, optional
        See :func:`decision_maps`.
    strip_rows : int
        Rows per strip (the result does not depend on it).
    origin : (row, col)
        Where ``image`` starts in a larger image (see :func:`segment_strips`).

    Returns
    -------
    Segmentation
    """
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"expected an (M, N, 3) uint8 RGB image, got {image.dtype} {image.shape}")
    valid = np.ones(image.shape[:2], bool) if valid is None else np.asarray(valid, bool)
    prob = np.empty((len(model.classes),) + image.shape[:2], np.float32)
    for strip in segment_strips(lambda r0, r1: (image[r0:r1], valid[r0:r1]), image.shape[:2], model,
                                n_jobs=n_jobs, strip_rows=strip_rows, progress=progress, origin=origin):
        a, b = strip.rows
        prob[:, a:b] = strip.probabilities
    return Segmentation(prob, model.classes, valid)


def smoothing_radius(model: SegmentationModel) -> int:
    """Rows of decisions that the Gaussian smoothing reads on each side (OpenCV's kernel radius)."""
    if model.smooth_sigma <= 0:
        return 0
    return int(round(model.smooth_sigma * 4)) + 1
