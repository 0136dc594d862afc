"""Photometric normalisation: the same land under another light gives the same image to segment.

Another flight, camera or year changes an orthophoto's bands globally: a
darker or brighter exposure (``v * 0.85``), another white balance (red up,
blue down), another tone curve.  Every raster is normalised before anything
reads it: per band, a gain takes the 90th percentile of the raster's valid
pixels (its bright ground: bare soil, tracks, roofs; about 200 of 255 on the
training tiles, within 4 % of each other) onto a reference (the training
tiles' mean, stored in the SVM model, :attr:`SegmentationModel.photometric`),
through one 256-entry look-up table per band.  A tile and its darker, brighter
or warmer copy then become the same image, up to 8-bit rounding and clipping;
every later stage (the SVM's colour bins, the fusion stage's luminance cues
and rules, the row stage, the pictures) reads the normalised image, so the
rules' luminance thresholds are relative to the raster's own bright ground.
A tone curve is undone only at the bright end.  (Mapping two percentiles,
10th and 90th, affinely in ``log v`` undoes a tone curve too, but the 10th
percentile follows what a tile shows, from 64 to 134 on the four training
tiles, and the SVM trained that way lost most of its vineyard on held-out
tiles: see the README.)

The percentile is measured once per raster (a strided sample of at most
about a million pixels, read as whole rows), so the blocks of a large
raster, its dask tasks and the raster read whole share one table: their
maps stay identical.
"""

from __future__ import annotations

import math
from dataclasses import replace

import cv2
import numpy as np

__all__ = ["QUANTILES", "band_log_quantiles", "lookup_table", "apply_table", "reference_of", "PhotometricSource",
           "normalise_image", "normalised_source", "check_reference", "augment"]

#: the percentile of intensity that is matched, per band (the raster's bright ground: bare soil, tracks)
QUANTILES = (0.90,)
#: pixels sampled per raster (a strided grid) to measure them
MAX_SAMPLES = 1 << 20
#: rows read at a time when a raster is sampled whole
STRIP_ROWS = 512


def _quantiles_of_histogram(hist: np.ndarray) -> np.ndarray:
    """(len(QUANTILES),) log-intensity percentiles :data:`QUANTILES` of one band's 256-bin histogram; a level
    ``v`` spreads evenly over ``[v - 0.5, v + 0.5]`` (so the percentiles move smoothly with the image)."""
    total = float(hist.sum())
    cdf = np.concatenate([[0.0], np.cumsum(hist, dtype=np.float64)]) / total
    out = []
    for q in QUANTILES:
        k = int(np.searchsorted(cdf, q, side="right")) - 1  # cdf[k] <= q < cdf[k + 1]
        k = min(max(k, 0), 255)
        frac = (q - cdf[k]) / max(cdf[k + 1] - cdf[k], 1e-300)
        out.append(math.log(max(k - 0.5 + frac, 0.5)))
    return np.array(out)


def _histograms(image: np.ndarray, valid: np.ndarray | None) -> np.ndarray:
    px = image.reshape(-1, 3) if valid is None else image[valid]
    return np.stack([np.bincount(px[:, c], minlength=256)[:256] for c in range(3)])


def band_log_quantiles(source, *, max_samples: int = MAX_SAMPLES) -> np.ndarray | None:
    """(len(QUANTILES), 3) percentiles :data:`QUANTILES` of ``log v`` per band over a raster's valid pixels
    (None: none valid).

    ``source`` is a :class:`~vinemap.io.image.Tile`, a raster with ``read_rows``, a
    :class:`~vinemap.io.image.MosaicRaster` (read sheet by sheet, so each sheet is decoded once) or an
    ``(image, valid)`` pair.  Every ``s``-th pixel of every ``s``-th row is counted, ``s`` the smallest
    step that keeps the sample within about ``max_samples`` pixels; where that grid meets no valid pixel
    (a thin strip of data), every pixel is.
    """
    if isinstance(source, tuple):
        image, valid = source
        H, W = image.shape[:2]
    else:
        H, W = source.height, source.width
        image = getattr(source, "image", None)
        valid = getattr(source, "valid", None)
    s = max(1, math.ceil(math.sqrt(H * W / max_samples)))
    hist = np.zeros((3, 256), np.int64)
    if image is not None:
        hist += _histograms(np.ascontiguousarray(image[::s, ::s]), None if valid is None
                            else np.ascontiguousarray(valid[::s, ::s]))
    elif hasattr(source, "offsets") and hasattr(source, "tiles"):  # a mosaic: sheet by sheet
        for i, ((_, w, h, *_), (col, row)) in enumerate(zip(source.tiles, source.offsets)):
            sheet = source._reader(i)
            r0, c0 = (-row) % s, (-col) % s  # the sheet's first rows and columns on the global grid
            hist += _strided(sheet.read_window, h, w, s, r0, c0)
    else:
        hist += _strided(lambda a, b, c, d: source.read_rows(a, b), H, W, s, 0, 0)
    if hist[0].sum() == 0:
        if s > 1:
            return band_log_quantiles(source, max_samples=H * W)
        return None
    return np.stack([_quantiles_of_histogram(hist[c]) for c in range(3)], axis=1)


def _strided(read, H: int, W: int, s: int, r0: int, c0: int) -> np.ndarray:
    """Histograms of rows ``r0, r0 + s, ...`` and columns ``c0, c0 + s, ...`` of an H x W raster, read in
    windows of :data:`STRIP_ROWS` rows (every row of them when ``s`` is 1, else one row at a time)."""
    hist = np.zeros((3, 256), np.int64)
    if s == 1:
        for a in range(0, H, STRIP_ROWS):
            im, va = read(a, min(a + STRIP_ROWS, H), 0, W)
            hist += _histograms(np.ascontiguousarray(im[:, c0::s]), np.ascontiguousarray(va[:, c0::s]))
        return hist
    rows_im, rows_va = [], []
    rows = range(r0, H, s)
    for k, r in enumerate(rows):
        im, va = read(r, r + 1, 0, W)
        rows_im.append(im[:, c0::s])
        rows_va.append(va[:, c0::s])
        if len(rows_im) == 256 or k == len(rows) - 1:
            hist += _histograms(np.concatenate(rows_im), np.concatenate(rows_va))
            rows_im, rows_va = [], []
    return hist


def check_reference(ref) -> np.ndarray:
    """The model's reference percentiles as a (len(QUANTILES), 3) float64 array; ValueError if not valid."""
    try:
        a = np.asarray(ref, dtype=np.float64)
    except (OverflowError, TypeError, ValueError):
        a = np.full((0,), np.nan)
    if a.shape != (len(QUANTILES), 3) or not np.all(np.isfinite(a)) or np.any(a < math.log(0.5)) \
            or np.any(a > math.log(256)):
        raise ValueError(f"photometric reference {np.asarray(ref).tolist()!r} must be {len(QUANTILES)} x 3 log "
                         f"intensities (the {', '.join(f'{100 * q:g}th' for q in QUANTILES)} percentile per band)")
    return a


def lookup_table(measured: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(256, 3) uint8 table: per band, a gain that takes the ``measured`` percentile onto the ``reference`` one.

    The gain is clipped to 1/4..4 (a raster that is nearly black in a band is not blown up).
    """
    v = np.arange(256, dtype=np.float64)
    lut = np.empty((256, 3), np.uint8)
    for c in range(3):
        gain = math.exp(min(max(float(reference[0, c]) - float(measured[0, c]), -math.log(4)), math.log(4)))
        lut[:, c] = np.clip(np.rint(v * gain), 0, 255).astype(np.uint8)
    return lut


def apply_table(image: np.ndarray, lut: np.ndarray | None) -> np.ndarray:
    """The RGB ``image`` through the per-band table (the image itself when ``lut`` is None)."""
    if lut is None:
        return image
    img = np.ascontiguousarray(image, np.uint8)
    if img.size == 0:
        return img.copy()
    return cv2.LUT(img, np.ascontiguousarray(lut.reshape(1, 256, 3)))


def reference_of(quantiles: list[np.ndarray]) -> np.ndarray:
    """The reference percentiles of a training set: the mean of its tiles' :func:`band_log_quantiles`."""
    return check_reference(np.mean(np.stack(quantiles), axis=0))


class PhotometricSource:
    """A raster read through a per-band look-up table (same interface as the raster it wraps)."""

    def __init__(self, raw, lut: np.ndarray):
        self.raw = raw
        self.lut = np.ascontiguousarray(lut, np.uint8)

    def __getattr__(self, name):  # path, transform, crs, gsd, height, width, close, ...
        if name in ("raw", "lut"):
            raise AttributeError(name)
        return getattr(self.raw, name)

    def read_rows(self, r0: int, r1: int):
        image, valid = self.raw.read_rows(r0, r1)
        return apply_table(image, self.lut), valid

    def read_window(self, r0: int, r1: int, c0: int, c1: int):
        image, valid = self.raw.read_window(r0, r1, c0, c1)
        return apply_table(image, self.lut), valid

    def spec(self):
        """``("photometric", the wrapped raster's paths, its spec, table bytes)`` (None for a raster in memory):
        what :func:`vinemap.io.image.open_spec` reopens in a dask worker."""
        inner = self.raw.spec() if hasattr(self.raw, "spec") else None
        return None if inner is None else ("photometric", inner[1], inner, self.lut.tobytes())


def normalised_source(source, model):
    """``source`` as the model reads it: through :func:`lookup_table` when ``model.photometric`` is set.

    A :class:`~vinemap.io.image.Tile` becomes a tile with the normalised image; other rasters are wrapped
    (:class:`PhotometricSource`).  Without a reference, or without valid pixels, ``source`` itself.
    """
    ref = getattr(model, "photometric", None)
    if ref is None:
        return source
    q = band_log_quantiles(source)
    if q is None:
        return source
    lut = lookup_table(q, np.asarray(ref, np.float64))
    from .io.image import Tile

    if isinstance(source, Tile):
        return replace(source, image=apply_table(source.image, lut))
    return PhotometricSource(source, lut)


def normalise_image(image: np.ndarray, valid: np.ndarray | None, reference) -> np.ndarray:
    """One image normalised on its own percentiles (training tiles, scripts): the image itself without a reference."""
    if reference is None:
        return image
    q = band_log_quantiles((image, valid))
    return image if q is None else apply_table(image, lookup_table(q, np.asarray(reference, np.float64)))


def augment(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A copy of an RGB tile under a random change of light, for training the fusion stage (not the changes
    ``scripts/shift_eval.py`` scores with, but of their kinds): exposure x 0.8-1.2, a tone curve
    ``v^g`` with g in 0.75-1.33, per-band gains 0.92-1.08, a Gaussian blur of 0.4-1.0 px on one copy in
    three (drawn at random), and JPEG at quality 50-90 with probability 1/2."""
    x = np.asarray(image, np.float64) / 255
    s = rng.uniform(0.8, 1.2)
    g = math.exp(rng.uniform(math.log(0.75), math.log(1.33)))
    gains = rng.uniform(0.92, 1.08, 3)
    x = np.clip(x ** g * s * gains, 0, 1) * 255
    sigma = rng.choice([0.0, 0.0, rng.uniform(0.4, 1.0)])
    if sigma > 0:
        x = np.stack([cv2.GaussianBlur(x[..., c], (0, 0), sigma) for c in range(3)], axis=-1)
    out = np.clip(np.rint(x), 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        ok, data = cv2.imencode(".jpg", np.ascontiguousarray(out[..., ::-1]),
                                [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(50, 91))])
        out = np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
    return out
