"""hLBP colour descriptors (Ojala et al. LBP histograms split by colour).

Two descriptors from the paper (section 3):

``'by-colour'`` (*hLBP by colour*)
    One LBP(8, 2) uniform-pattern histogram per colour range: every pixel adds
    one count to bin ``colour_range * 59 + uniform_code``; 8 x 59 = 472 bins.
``'plus-colour'`` (*hLBP plus colour*)
    A 256-bin histogram of the plain LBP(8, 2) codes followed by an 8-bin
    histogram of the colour ranges: every pixel adds one count to bin
    ``code`` and one to bin ``256 + colour_range``; 264 bins.

Conventions (all exact, integer arithmetic):

* **Grey level** for LBP: ``gray = (77 R + 150 G + 29 B + 128) >> 8`` (ITU-R
  BT.601 luma in 8-bit fixed point), a ``uint8`` image.
* **LBP codes** are those of :func:`skimage.feature.local_binary_pattern`
  with ``P=8, R=2`` and ``method='nri_uniform'`` (59 codes) or ``'default'``
  (256 codes), computed on the whole tile (scikit-image's own border rule:
  neighbours outside the image read as 0).  scikit-image's bilinear weights
  come from absolute pixel positions, so a near-tie can fall differently in a
  crop: strips and blocks are computed with their absolute offsets
  (``row0``, ``col0``).
* **Colour range**: the RGB octant, each channel split at 128:
  ``4 * (R >= 128) + 2 * (G >= 128) + (B >= 128)``, in 0..7.
* **Histogram**: counts divided by the number of pixels in the block, so the
  by-colour histogram sums to 1 and each half of plus-colour sums to 1.
* **Dense windows**: the window of pixel ``(r, c)`` for window size ``w``
  covers rows ``r - w//2 .. r - w//2 + w - 1`` (and the same for columns),
  *clipped to the image*: near a border the window is smaller and the
  histogram is normalised by the number of pixels actually inside it.  So the
  dense histogram of a pixel equals :func:`block_histogram` of its clipped
  window.
* **Multi-scale**: a descriptor over several windows is the concatenation of
  the histograms of each window (each normalised on its own).

References
----------
.. [1] Ojala, T., Pietikainen, M., Maenpaa, T. "Multiresolution gray-scale
       and rotation invariant texture classification with local binary
       patterns", IEEE TPAMI 24(7), 2002. :DOI:`10.1109/TPAMI.2002.1017623`
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from . import _dense

__all__ = [
    "DESCRIPTORS",
    "Descriptor",
    "get_descriptor",
    "rgb_to_gray",
    "colour_ranges",
    "lbp_codes",
    "pixel_bins",
    "block_histogram",
    "window_bounds",
    "dense_histograms",
    "block_descriptors",
]

N_COLOUR_RANGES = 8
LBP_POINTS = 8
LBP_RADIUS = 2
#: rows of halo needed so that LBP of a strip equals LBP of the whole image
LBP_HALO = LBP_RADIUS + 1


@dataclass(frozen=True)
class Descriptor:
    """A per-pixel binning rule: each pixel adds one count to each of its bin maps."""

    name: str
    lbp_method: str  # skimage method
    n_codes: int
    n_bins: int
    n_maps: int  # how many bins one pixel increments


DESCRIPTORS = {
    "by-colour": Descriptor("by-colour", "nri_uniform", 59, 59 * N_COLOUR_RANGES, 1),
    "plus-colour": Descriptor("plus-colour", "default", 256, 256 + N_COLOUR_RANGES, 2),
}


def get_descriptor(name: str) -> Descriptor:
    """Look up a descriptor by name (``'by-colour'`` or ``'plus-colour'``)."""
    try:
        return DESCRIPTORS[name]
    except KeyError:
        raise ValueError(
            f"descriptor == {name!r}, must be one of {sorted(DESCRIPTORS)}."
        ) from None


def _check_rgb(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.ndim != 3 or image.shape[-1] != 3:
        raise ValueError(f"expected an (M, N, 3) RGB image, got shape {image.shape}")
    if image.dtype != np.uint8:
        raise ValueError(f"expected a uint8 RGB image, got dtype {image.dtype}; convert to 8 bits first")
    return image


def rgb_to_gray(image: np.ndarray) -> np.ndarray:
    """Integer BT.601 luma of an RGB uint8 image.

    Examples
    --------
    >>> rgb_to_gray(np.array([[[255, 255, 255], [255, 0, 0], [0, 0, 0]]], np.uint8))
    array([[255,  77,   0]], dtype=uint8)
    """
    image = _check_rgb(image)
    r, g, b = (image[..., i].astype(np.uint16) for i in range(3))
    return ((77 * r + 150 * g + 29 * b + 128) >> 8).astype(np.uint8)


def colour_ranges(image: np.ndarray) -> np.ndarray:
    """RGB octant of every pixel: ``4*(R>=128) + 2*(G>=128) + (B>=128)``.

    Examples
    --------
    >>> colour_ranges(np.array([[[0, 0, 0], [128, 0, 0], [0, 200, 127], [255, 255, 255]]], np.uint8))
    array([[0, 4, 2, 7]], dtype=uint8)
    """
    image = _check_rgb(image)
    top = image >> 7  # 1 where the channel is >= 128
    return (top[..., 0] << 2) | (top[..., 1] << 1) | top[..., 2]


_RP = np.round(-LBP_RADIUS * np.sin(2 * np.pi * np.arange(LBP_POINTS, dtype=np.double) / LBP_POINTS), 5)
_CP = np.round(LBP_RADIUS * np.cos(2 * np.pi * np.arange(LBP_POINTS, dtype=np.double) / LBP_POINTS), 5)
_LUT = {"nri_uniform": _dense.lbp_code_lut(True), "default": _dense.lbp_code_lut(False)}


def lbp_codes(gray: np.ndarray, method: str = "nri_uniform", *, row0: int = 0, col0: int = 0,
              n_jobs: int | None = None) -> np.ndarray:
    """LBP(8, 2) codes of a grey image, bit-identical to scikit-image's, as uint8.

    A parallel numba kernel (:func:`vinemap._dense.lbp_8_2`) that repeats
    :func:`skimage.feature.local_binary_pattern`'s arithmetic; the tests
    check it against scikit-image on random images and on the real tiles.

    Parameters
    ----------
    gray : (M, N) uint8 array
    method : {'nri_uniform', 'default'}
    row0, col0 : int
        Row and column of the whole image where ``gray`` starts, when ``gray``
        is a strip or a window: codes at least 2 pixels from a cut then equal
        the whole image's.
    n_jobs : int, optional
        Threads (at most numba's ``NUMBA_NUM_THREADS``); default: numba's
        setting, every CPU unless set otherwise.
    """
    if method not in ("nri_uniform", "default"):
        raise ValueError(f"method == {method!r}, must be 'nri_uniform' or 'default'.")
    gray = np.ascontiguousarray(gray, np.uint8)
    if gray.ndim != 2:
        raise ValueError(f"expected a 2-D grey image, got shape {gray.shape}")
    out = np.empty(gray.shape, np.uint8)
    from ._jit import note_compile

    note_compile("the LBP and SVM kernels", _dense.lbp_8_2, _dense.rbf_band, _dense.window_sqnorms,
                 _dense.init_vertical)
    if n_jobs is None:
        _dense.lbp_8_2(gray, _RP, _CP, _LUT[method], int(row0), int(col0), out)
        return out
    import numba

    before = numba.get_num_threads()
    numba.set_num_threads(max(1, min(int(n_jobs), numba.config.NUMBA_NUM_THREADS)))
    try:
        _dense.lbp_8_2(gray, _RP, _CP, _LUT[method], int(row0), int(col0), out)
    finally:
        numba.set_num_threads(before)
    return out


def lbp_codes_reference(gray: np.ndarray, method: str = "nri_uniform") -> np.ndarray:
    """LBP(8, 2) codes from scikit-image itself (the plain reference)."""
    from skimage.feature import local_binary_pattern

    codes = local_binary_pattern(np.asarray(gray, np.uint8), LBP_POINTS, LBP_RADIUS, method=method)
    return codes.astype(np.uint8)


def pixel_bins(image: np.ndarray, descriptor: str = "by-colour", *, reference: bool = False,
               row0: int = 0, col0: int = 0, n_jobs: int | None = None) -> np.ndarray:
    """The histogram bins every pixel contributes to.

    Parameters
    ----------
    image : (M, N, 3) uint8 array
        RGB tile.
    descriptor : {'by-colour', 'plus-colour'}
    reference : bool
        Use scikit-image's LBP instead of the (identical) fast kernel.
    row0, col0 : int
        First row and column of ``image`` in the whole tile (strips, blocks);
        see :func:`lbp_codes`.
    n_jobs : int, optional
        Threads for the LBP kernel; see :func:`lbp_codes`.

    Returns
    -------
    bins : (n_maps, M, N) int16 array
        ``n_maps`` is 1 for by-colour (bin in 0..471) and 2 for plus-colour
        (LBP code in 0..255, then 256 + colour range).
    """
    d = get_descriptor(descriptor)
    colour = colour_ranges(image)
    gray = rgb_to_gray(image)
    if reference:
        if row0 or col0:
            raise ValueError("the scikit-image reference works on whole tiles only (row0 and col0 must be 0)")
        codes = lbp_codes_reference(gray, d.lbp_method)
    else:
        codes = lbp_codes(gray, d.lbp_method, row0=row0, col0=col0, n_jobs=n_jobs)
    if d.name == "by-colour":
        bins = np.empty((1,) + codes.shape, np.int16)
        np.multiply(colour, d.n_codes, out=bins[0], dtype=np.int16)
        bins[0] += codes
        return bins
    bins = np.empty((2,) + codes.shape, np.int16)
    bins[0] = codes
    np.add(colour, 256, out=bins[1], dtype=np.int16)
    return bins


def block_histogram(bins: np.ndarray, n_bins: int) -> np.ndarray:
    """Normalised histogram of one block of pixel bins.

    Parameters
    ----------
    bins : (n_maps, m, n) int array
        A block cut out of :func:`pixel_bins`.
    n_bins : int
        Descriptor length (472 or 264).

    Returns
    -------
    hist : (n_bins,) float64 array
        Counts divided by the number of pixels ``m * n``.

    Examples
    --------
    >>> b = np.array([[[0, 1], [1, 3]]])
    >>> block_histogram(b, 4)
    array([0.25, 0.5 , 0.  , 0.25])
    """
    bins = np.asarray(bins)
    n_pix = bins.shape[1] * bins.shape[2]
    if n_pix == 0:
        raise ValueError("empty block")
    return np.bincount(bins.ravel(), minlength=n_bins).astype(np.float64) / n_pix


def window_bounds(index: np.ndarray | int, size: int, window: int) -> tuple[np.ndarray, np.ndarray]:
    """Clipped window ``[start, stop)`` along one axis for pixel ``index``.

    Examples
    --------
    >>> window_bounds(np.arange(5), 5, 4)
    (array([0, 0, 0, 1, 2]), array([2, 3, 4, 5, 5]))
    """
    index = np.asarray(index)
    lo = window // 2
    start = np.clip(index - lo, 0, size)
    stop = np.clip(index - lo + window, 0, size)
    return start, stop


def block_descriptors(bins: np.ndarray, centres: np.ndarray, windows: Sequence[int], n_bins: int) -> np.ndarray:
    """Descriptors of the (clipped) windows centred on given pixels.

    Parameters
    ----------
    bins : (n_maps, M, N) int array
        From :func:`pixel_bins`.
    centres : (K, 2) int array
        ``(row, col)`` of each window's centre pixel.
    windows : sequence of int
        Window sizes; the descriptor is their histograms concatenated.
    n_bins : int
        Bins of one histogram.

    Returns
    -------
    X : (K, n_bins * len(windows)) float64 array
    """
    centres = np.asarray(centres, dtype=np.int64).reshape(-1, 2)
    _, H, W = bins.shape
    out = np.empty((len(centres), n_bins * len(windows)))
    for k, (r, c) in enumerate(centres):
        for j, w in enumerate(windows):
            r0, r1 = window_bounds(r, H, w)
            c0, c1 = window_bounds(c, W, w)
            out[k, j * n_bins:(j + 1) * n_bins] = block_histogram(bins[:, r0:r1, c0:c1], n_bins)
    return out


def dense_histograms(bins: np.ndarray, windows: Sequence[int], n_bins: int) -> np.ndarray:
    """Plain reference: the descriptor of every pixel, one window at a time.

    This is the slow, obviously-correct implementation used by the tests and
    the benchmark; :mod:`vinemap.segment` never forms this array.

    Returns
    -------
    X : (M, N, n_bins * len(windows)) float64 array
    """
    _, H, W = bins.shape
    rr, cc = np.mgrid[:H, :W]
    centres = np.stack([rr.ravel(), cc.ravel()], axis=1)
    return block_descriptors(bins, centres, windows, n_bins).reshape(H, W, -1)
