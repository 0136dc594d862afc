"""Vine rows and inter-row corridors: the paper's stage 2 (row-level maps).

The row stage measures the planting pattern of each vineyard from the image
and turns the solid vineyard obstacle into vine rows (occupied) and the
corridors between them (free).  Settings are :class:`RowOptions`; the README
("Row-level maps") gives the figures on the real tiles.

1. **Where to look.**  The given vineyard, the unknown cells, and (with
   ``periodic_cue``) every 16 m cell whose 32 m window has a strong spectrum
   peak at a vine-row period (:func:`periodic_windows`): rows that the colour
   model missed are found too.
2. **Parcel frequency.**  A 2-D FFT of the grey image over each connected
   region (mean removed, tapered over 2 m at its edge) has peaks at the row
   frequencies, searched in the annulus of periods ``min_spacing`` ..
   ``max_spacing``; the periodic windows inside the region seed further peaks,
   so a block merged with larger ones keeps its own direction.
3. **Local phase.**  Each peak's one-sided Gaussian band-pass gives every
   pixel an amplitude and a phase; the phase follows rows that bend, and its
   gradient is the local row frequency.  A row centre is where the phase is pi
   (vines are dark).  The band-pass is demodulated (:class:`_Band`): only the
   bins round the peak are inverse-transformed, on a coarse grid, and
   interpolated back with the carrier at the pixels needed.
4. **Blocks.**  Per pixel the most periodic peak over ~4 m wins, so merged
   patches split into blocks.  Two peaks 50-95 degrees apart form a
   ``"grid"`` (goblet bushes) where the gaps between plants along the rows are
   nearly as contrasted as the inter-rows (``grid_gaps``), else ``"rows"``.
5. **Map.**  Where the pattern is measured (band amplitude at least
   ``min_periodicity`` of the local contrast) a cell is occupied within half
   the row width of a row centre (grids: in both directions, the bushes) and
   free otherwise; the row width is measured from the grey profile across the
   rows unless given.  Nothing is guessed elsewhere: unmeasured vineyard stays
   occupied, except ground as bright as the block's inter-rows (headlands,
   missing vines, the band-pass ringing past the end of a planting), which is
   free; a region with no measurable pattern is an ``"unclear"`` parcel and
   stays a whole obstacle.
6. **Vectors.**  Row centrelines are traced through the dark half-period
   bands, each band pixel voting for its centreline point along the local
   phase gradient, averaged every 1 m along the row; corridors are mid-lines
   of adjacent rows, ending where the shorter row ends or at a gap over 4 m.

Example
-------
>>> import numpy as np
>>> from vinemap.rows import detect_rows, RowOptions
>>> rr, cc = np.mgrid[0:200, 0:200]
>>> grey = 150 - 80 * (np.cos(2 * np.pi * cc / 12.0) > 0.6)   # dark rows every 3 m, running north
>>> rgb = np.repeat(grey[..., None], 3, axis=2).astype(np.uint8)
>>> vineyard = np.zeros((200, 200), bool); vineyard[20:180, 20:180] = True
>>> grid = np.where(vineyard, 100, 0).astype(np.int8)
>>> res = detect_rows(rgb, vineyard, grid, resolution=0.25)
>>> p = res.parcels[0]
>>> p.pattern, round(p.azimuth_deg) % 180, round(p.spacing_m, 1)
('rows', 0, 3.0)
>>> int(res.grid[100, 96]), int(res.grid[100, 102])   # a row centre (column 96) and the corridor beside it
(100, 0)
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import fft as sfft

from .errors import UsageError
from .grid import FREE, OCCUPIED, UNKNOWN
from .planning.corridors import corridor_check, passable  # noqa: F401 - corridor_check: its old home
from .planning.search import free_space

log = logging.getLogger("vinemap")

__all__ = ["RowOptions", "Parcel", "RowLine", "RowResult", "detect_rows", "periodic_windows", "azimuth_deg",
           "corridor_check", "passable", "read_rows_truth", "score_rows"]

@dataclass(frozen=True)
class RowOptions:
    """Settings of the row stage (metres unless said otherwise)."""

    min_spacing: float = 2.2
    max_spacing: float = 4.4
    row_width: float | None = None  # None: measured from the image
    width_level: float = 0.4  # the measured row is where the grey profile is in the darkest 40 % of its range
    min_parcel_area: float = 400.0  # m^2: smaller vineyard components are left as they are
    min_prominence: float = 8.0  # parcel spectrum peak / annulus median
    min_periodicity: float = 0.3  # band amplitude / local contrast (1: a pure sinusoid) below which rows are not measured
    grid_partner: float = 0.2  # a second axis this periodic (relative to the first) may make a grid
    grid_gaps: float = 0.8  # ... if the grey contrast along the rows reaches this share of that across them
    min_measured: float = 0.3  # a block measured on less of its area is "unclear"
    angular_sigma_deg: float = 15.0  # band-pass width across directions
    radial_sigma: float = 0.2  # band-pass width in frequency, relative to the row frequency
    bare_ground: bool = True  # unmeasured but bare (bright) vineyard ground is free
    corridor_clearance: float = 0.35  # corridor entries/exits are moved inwards to this clearance (m)
    periodic_cue: bool = True  # also look for rows where 32 m windows are periodic, outside the given vineyard
    window_concentration: float = 0.15  # share of a window's energy in its row peak
    window_amplitude: float = 15.0  # grey levels
    route_radius: float = 0.35  # m: the robot the route graph (NAME.TAG_route.geojson) is drivable for
    #: spectrum peaks (row directions and spacings) measured per vineyard component at most: the three
    #: strongest of its spectrum, then those of its periodic 32 m windows (strongest first).  A component
    #: that joins many parcels (through tracks the colour model calls vineyard) needs one per direction: 8
    #: left a parcel of pnoa_0398_3-1_1 without its own (corridors passable 52/63 there, 58/63 with 16)
    max_directions: int = 16

    def __post_init__(self):
        if not (isinstance(self.route_radius, (int, float)) and math.isfinite(self.route_radius)
                and 0 <= self.route_radius <= 10):
            raise UsageError(f"--robot-radius == {self.route_radius!r}, must be a number of metres in 0..10")
        for name in ("min_spacing", "max_spacing", "min_prominence", "min_periodicity", "radial_sigma",
                     "angular_sigma_deg"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise UsageError(f"RowOptions.{name} == {v!r}, must be a finite number > 0")
        if self.min_spacing >= self.max_spacing:
            raise UsageError(f"RowOptions.min_spacing ({self.min_spacing}) must be < max_spacing "
                             f"({self.max_spacing})")
        if self.row_width is not None and not (math.isfinite(self.row_width) and self.row_width > 0):
            raise UsageError(f"--row-width == {self.row_width!r}, must be a finite number > 0")
        if isinstance(self.max_directions, bool) or not isinstance(self.max_directions, int) \
                or not 1 <= self.max_directions <= 64:
            raise UsageError(f"RowOptions.max_directions == {self.max_directions!r}, must be an integer in 1..64")
        if not (0 <= self.min_measured <= 1 and 0 < self.grid_partner <= 1):
            raise UsageError("RowOptions.min_measured and grid_partner must lie in [0, 1]")


@dataclass
class Parcel:
    """A vineyard block and its measured planting pattern.

    ``pattern`` is ``"rows"``, ``"grid"`` or ``"unclear"``.  Azimuths are the
    row direction in degrees clockwise from grid north (image up), in
    [0, 180); ``azimuth2_deg``/``spacing2_m`` are the second axis of a grid.
    ``mask`` is the block's boolean mask over ``bbox`` (r0, c0, r1, c1).
    """

    id: int
    segment: int  # the vineyard component it belongs to
    pattern: str
    bbox: tuple[int, int, int, int]
    mask: np.ndarray = field(repr=False)
    azimuth_deg: float | None = None
    spacing_m: float | None = None
    azimuth2_deg: float | None = None
    spacing2_m: float | None = None
    row_width_m: float | None = None
    confidence: float = 0.0
    measured_share: float = 0.0

    @property
    def area_px(self) -> int:
        return int(self.mask.sum())


@dataclass
class RowLine:
    """A row centreline or a corridor mid-line: (K, 2) float (row, col) pixel positions (centres at integers)."""

    kind: str  # "row" or "corridor"
    parcel: int
    index: int
    points: np.ndarray
    direction: int = 1  # 1: the block's main direction, 2: a grid's second axis

    def length_px(self) -> float:
        d = np.diff(self.points, axis=0)
        return float(np.hypot(d[:, 0], d[:, 1]).sum())


@dataclass
class RowResult:
    """The row-level grid and what was measured.

    ``parcel_labels`` is an (H, W) int32 image of block ids (0 outside any
    block); ``measured`` is True where the row pattern set the cell.
    """

    grid: np.ndarray
    parcels: list[Parcel]
    lines: list[RowLine]
    parcel_labels: np.ndarray
    measured: np.ndarray

    @property
    def rows(self) -> list[RowLine]:
        return [ln for ln in self.lines if ln.kind == "row"]

    @property
    def corridors(self) -> list[RowLine]:
        return [ln for ln in self.lines if ln.kind == "corridor"]

    def parcel(self, pid: int) -> Parcel:
        for p in self.parcels:
            if p.id == pid:
                return p
        raise KeyError(pid)


def azimuth_deg(k_row: float, k_col: float) -> float:
    """Row azimuth (degrees clockwise from image up, in [0, 180)) of rows whose normal frequency is (k_row, k_col).

    >>> azimuth_deg(0.0, 1.0), azimuth_deg(1.0, 0.0), round(azimuth_deg(1.0, 1.0), 6)
    (0.0, 90.0, 45.0)
    """
    # row direction is perpendicular to k: (dr, dc) = (-k_col, k_row); east = dc, north = -dr
    east, north = k_row, k_col
    return float(math.degrees(math.atan2(east, north)) % 180.0)


# --------------------------------------------------------------------------- spectrum
@dataclass
class _Peak:
    k: np.ndarray  # (k_row, k_col) cycles/px, in the half plane k_col >= 0
    power: float
    prominence: float

    @property
    def freq(self) -> float:
        return float(np.hypot(*self.k))

    @property
    def angle(self) -> float:  # direction of k modulo pi
        return float(math.atan2(self.k[0], self.k[1]) % math.pi)


def _angle_diff(a: float, b: float) -> float:
    """Smallest difference of two directions modulo pi (radians, in [0, pi/2])."""
    d = abs(a - b) % math.pi
    return min(d, math.pi - d)


def _refine(spec_power: np.ndarray, fr: np.ndarray, fc: np.ndarray, i: int, j: int) -> np.ndarray:
    """Sub-bin frequency of the spectrum peak at bin (i, j): a parabola through the log power on each axis.

    ``spec_power`` is a block of the spectrum ordered by frequency (``fr``, ``fc`` evenly spaced)."""
    H, W = spec_power.shape
    p = float(spec_power[i, j])

    def offset(a, b, c):
        a, b, c = (math.log(max(float(v), 1e-30)) for v in (a, b, c))
        den = a - 2 * b + c
        return 0.0 if den >= 0 else max(-0.5, min(0.5, 0.5 * (a - c) / den))

    di = offset(spec_power[max(i - 1, 0), j], p, spec_power[min(i + 1, H - 1), j])
    dj = offset(spec_power[i, max(j - 1, 0)], p, spec_power[i, min(j + 1, W - 1)])
    step_r = float(fr[1] - fr[0]) if H > 1 else 0.0
    step_c = float(fc[1] - fc[0]) if W > 1 else 0.0
    k = np.array([fr[i] + di * step_r, fc[j] + dj * step_c])
    if k[1] < 0 or (k[1] == 0 and k[0] < 0):
        k = -k
    return k


def _find_peaks(spec_power: np.ndarray, fr: np.ndarray, fc: np.ndarray, fmin: float, fmax: float,
                opts: RowOptions, seeds: list[np.ndarray] = (), max_peaks: int = 3) -> list[_Peak]:
    """Spectrum peaks in the annulus: the strongest local maxima, then the strongest near each seed.

    Seeds are the row frequencies of periodic 32 m windows inside the component, so that a block
    merged with larger ones keeps its own direction even when its peak is weak in the whole; at most
    ``opts.max_directions`` peaks in all.
    """
    max_seeded = max(max_peaks, opts.max_directions)
    H, W = spec_power.shape
    f2 = np.float32(fr)[:, None] ** 2 + np.float32(fc)[None, :] ** 2
    ring = (f2 >= np.float32(fmin * fmin)) & (f2 <= np.float32(fmax * fmax))
    if not ring.any():
        return []
    in_ring = spec_power[ring]
    top = float(in_ring.max())
    if not top > 0:
        return []
    sample = in_ring[:: max(1, len(in_ring) // 200000)]
    bg = max(float(np.median(sample)), 1e-9 * top)  # a noiseless pattern has an empty background
    mx = cv2.dilate(spec_power, np.ones((3, 3), np.uint8))
    cand = ring & (spec_power >= mx) & (spec_power >= opts.min_prominence * bg)
    idx = np.flatnonzero(cand)
    order = idx[np.argsort(spec_power.ravel()[idx])[::-1]][:50]
    peaks: list[_Peak] = []

    def add(i, j) -> bool:
        p = float(spec_power[i, j])
        pk = _Peak(_refine(spec_power, fr, fc, i, j), p, p / bg)
        if any(_angle_diff(pk.angle, q.angle) < math.radians(6) and abs(pk.freq / q.freq - 1) < 0.1 for q in peaks):
            return False
        peaks.append(pk)
        return True

    for flat in order:
        i, j = divmod(int(flat), W)
        if peaks and spec_power[i, j] < 0.02 * peaks[0].power:
            break
        add(i, j)
        if len(peaks) == max_peaks:
            break
    step_r, step_c = float(fr[1] - fr[0]), float(fc[1] - fc[0])
    for k in seeds:
        # the strongest local maximum within a window's frequency resolution (1/128 cycles/px) of the seed
        ci, cj = int(round((k[0] - fr[0]) / step_r)), int(round((k[1] - fc[0]) / step_c))
        ri, rj = max(1, int(math.ceil(1 / 128 / step_r))), max(1, int(math.ceil(1 / 128 / step_c)))
        ii = np.clip(np.arange(ci - ri, ci + ri + 1), 0, H - 1)
        jj = np.clip(np.arange(cj - rj, cj + rj + 1), 0, W - 1)
        sub = np.where(cand[np.ix_(ii, jj)], spec_power[np.ix_(ii, jj)], 0)
        if sub.max() <= 0:
            continue
        a, b = np.unravel_index(int(sub.argmax()), sub.shape)
        add(int(ii[a]), int(jj[b]))
        if len(peaks) >= max_seeded:
            break
    return peaks


def periodic_windows(grey: np.ndarray, resolution: float, options: RowOptions | None = None, n_jobs: int = 1):
    """Row periodicity of 32 m windows on a 16 m grid: a vineyard cue independent of the colour model.

    Each window's grey level (Hann-tapered) is Fourier transformed; its
    strongest peak in the row-period annulus is kept when the 3x3 bins round
    it hold at least ``window_concentration`` of the window's (non-DC)
    energy and its amplitude reaches ``window_amplitude`` grey levels.

    Where the shortest row period spans at least 8 pixels, the windows are
    analysed on the image averaged 2 x 2 (the same 32 m windows and row
    frequencies, a quarter of the work).

    Returns
    -------
    cells : (H, W) bool
        The central 16 m cell of every periodic window.
    seeds : list of (y0, x0, y1, x1, k, strength) tuples
        Each periodic cell's pixel bounds, its row frequency (k_row, k_col)
        in cycles/px and its strength (concentration times amplitude).
    """
    opts = options or RowOptions()
    g = np.asarray(grey, np.float32)
    H, W = g.shape
    if opts.min_spacing / resolution < 8 or min(H, W) < 4:
        return _periodic_windows_at(g, resolution, opts, n_jobs)
    small = cv2.resize(g, (W // 2, H // 2), interpolation=cv2.INTER_AREA)
    cells_small, seeds_small = _periodic_windows_at(small, 2 * resolution, opts, n_jobs)
    cells = cv2.resize(cells_small.astype(np.uint8), (W, H), interpolation=cv2.INTER_NEAREST).astype(bool)

    def up(v, n_small, n_full):  # a cell edge back on the full grid (the last one at the border)
        return n_full if v == n_small else min(n_full, 2 * v)

    hs, ws = small.shape
    seeds = [(up(y0, hs, H), up(x0, ws, W), up(y1, hs, H), up(x1, ws, W), k / 2.0, strength)
             for y0, x0, y1, x1, k, strength in seeds_small]
    return cells, seeds


def _periodic_windows_at(g: np.ndarray, resolution: float, opts: RowOptions, n_jobs: int):
    """:func:`periodic_windows` on one grid (no decimation)."""
    from numpy.lib.stride_tricks import sliding_window_view

    H, W = g.shape
    win = 1 << max(5, int(round(math.log2(32.0 / resolution))))
    st = win // 2
    cells = np.zeros((H, W), bool)
    seeds = []
    if H < win or W < win:
        return cells, seeds
    hw = np.hanning(win).astype(np.float32)
    w2 = hw[:, None] * hw[None, :]
    fr = sfft.fftfreq(win)[:, None]
    fc = sfft.rfftfreq(win)[None, :]
    f = np.hypot(fr, fc)
    ring = (f >= resolution / opts.max_spacing) & (f <= resolution / opts.min_spacing)
    dc = f < 2.0 / win
    rs = list(range(0, H - win + 1, st))
    cs = list(range(0, W - win + 1, st))
    view = sliding_window_view(g, (win, win))
    nfc = fc.shape[1]
    for a, r in enumerate(rs):
        v = view[r, ::st][: len(cs)]
        x = (v - v.mean(axis=(1, 2), keepdims=True)) * w2
        F = sfft.rfft2(x, workers=n_jobs)
        P = F.real ** 2 + F.imag ** 2
        flat = np.where(ring, P, 0).reshape(len(cs), -1)
        idx = flat.argmax(1)
        i, j = np.divmod(idx, nfc)
        e = np.zeros(len(cs), np.float64)
        n = np.arange(len(cs))
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                e += P[n, (i + di) % win, np.clip(j + dj, 0, nfc - 1)]
        tot = np.where(dc, 0, P).sum(axis=(1, 2))
        conc = e / np.maximum(tot, 1e-9)
        amp = 2 * np.sqrt(e) / float(w2.sum())
        good = (conc >= opts.window_concentration) & (amp >= opts.window_amplitude)
        for b in np.flatnonzero(good):
            c = cs[b]
            y0 = 0 if a == 0 else r + st // 2
            y1 = H if a == len(rs) - 1 else r + st // 2 + st
            x0 = 0 if b == 0 else c + st // 2
            x1 = W if b == len(cs) - 1 else c + st // 2 + st
            cells[y0:y1, x0:x1] = True
            k = np.array([fr[i[b], 0], fc[0, j[b]]])
            seeds.append((y0, x0, y1, x1, k, float(conc[b] * amp[b])))
    return cells, seeds


class _Band:
    """A peak's band-pass, demodulated and decimated: R(r, c) = carrier(r, c) * B(r * m_r / h, c * m_c / w)."""

    def __init__(self, F: np.ndarray, k: np.ndarray, m: tuple[int, int], opts: RowOptions, n_jobs: int):
        h, w = F.shape
        m_r, m_c = m
        self.br, self.bc = int(round(k[0] * h)), int(round(k[1] * w))
        dr = np.arange(m_r) - m_r // 2
        dc = np.arange(m_c) - m_c // 2
        ri, ci = (self.br + dr) % h, (self.bc + dc) % w
        fr = ((self.br + dr) / h).astype(np.float32)[:, None]
        fc = ((self.bc + dc) / w).astype(np.float32)[None, :]
        f0 = float(np.hypot(*k))
        f = np.sqrt(fr * fr + fc * fc)
        dth = (np.arctan2(fr, fc) - np.float32(math.atan2(k[0], k[1])) + np.float32(np.pi)) % np.float32(2 * np.pi)
        dth -= np.float32(np.pi)
        G = np.exp(np.float32(-0.5) * ((f - np.float32(f0)) / np.float32(opts.radial_sigma * f0)) ** 2
                   - np.float32(0.5) * (dth / np.float32(math.radians(opts.angular_sigma_deg))) ** 2)
        small = np.zeros((m_r, m_c), np.complex64)
        small[np.ix_(dr % m_r, dc % m_c)] = F[np.ix_(ri, ci)] * G
        self.low = (sfft.ifft2(small, workers=n_jobs) * np.float32(m_r * m_c / (h * w))).astype(np.complex64)
        self.shape = (h, w)

    def gather(self, a: np.ndarray, rr: np.ndarray, cc: np.ndarray, interp=cv2.INTER_LINEAR) -> np.ndarray:
        """Values of a decimated-grid array at crop pixels (rr, cc), interpolated."""
        h, w = self.shape
        m_r, m_c = self.low.shape
        n = len(rr)
        width = 4096
        rows = max(1, -(-n // width))
        mx = np.zeros(rows * width, np.float32)
        my = np.zeros(rows * width, np.float32)
        mx[:n] = cc * np.float32(m_c / w)
        my[:n] = rr * np.float32(m_r / h)
        out = cv2.remap(a, mx.reshape(rows, width), my.reshape(rows, width), interp, borderMode=cv2.BORDER_WRAP)
        return out.reshape(rows * width, *a.shape[2:])[:n]

    def response_at(self, rr: np.ndarray, cc: np.ndarray) -> np.ndarray:
        """R (complex64) at crop pixels (rr, cc)."""
        h, w = self.shape
        if not hasattr(self, "_two"):
            self._two = np.dstack([self.low.real, self.low.imag]).astype(np.float32)
        if not hasattr(self, "_carrier"):  # separable: one table per axis
            self._carrier = (np.exp(2j * np.pi * ((self.br * np.arange(h)) % h) / h).astype(np.complex64),
                             np.exp(2j * np.pi * ((self.bc * np.arange(w)) % w) / w).astype(np.complex64))
        up = self.gather(self._two, rr, cc, cv2.INTER_CUBIC)
        z = up[:, 0] + np.complex64(1j) * up[:, 1]
        z *= self._carrier[0][rr]
        z *= self._carrier[1][cc]
        return z

    @staticmethod
    def _phase_step(b: np.ndarray, axis: int) -> np.ndarray:
        """Phase change of b per sample along an axis (central differences, one-sided at the ends)."""
        b = np.moveaxis(b, axis, 0)
        d = np.empty(b.shape, np.float32)
        if b.shape[0] < 2:
            d[:] = 0
        else:
            d[1:-1] = np.angle(b[2:] * np.conj(b[:-2])) / 2
            d[0] = np.angle(b[1] * np.conj(b[0]))
            d[-1] = np.angle(b[-1] * np.conj(b[-2]))
        return np.moveaxis(d, 0, axis)

    def kfield_low(self) -> tuple[np.ndarray, np.ndarray]:
        """Local frequency (k_row, k_col) in cycles/px on the decimated grid: the carrier plus B's phase gradient."""
        if not hasattr(self, "_kf"):
            h, w = self.shape
            m_r, m_c = self.low.shape
            self._kf = ((self.br / h + self._phase_step(self.low, 0) * (m_r / (2 * np.pi * h))).astype(np.float32),
                        (self.bc / w + self._phase_step(self.low, 1) * (m_c / (2 * np.pi * w))).astype(np.float32))
        return self._kf

    def mean_frequency(self, low_mask: np.ndarray) -> np.ndarray | None:
        """The block's row frequency (k_row, k_col): the phase advance of B summed over neighbouring cells."""
        h, w = self.shape
        m_r, m_c = self.low.shape
        b = self.low
        both_r = low_mask[2:] & low_mask[:-2]
        both_c = low_mask[:, 2:] & low_mask[:, :-2]
        if not both_r.any() or not both_c.any():
            return None
        sr = (b[2:] * np.conj(b[:-2]))[both_r].sum()
        sc = (b[:, 2:] * np.conj(b[:, :-2]))[both_c].sum()
        return np.array([self.br / h + np.angle(sr) / 2 * m_r / (2 * np.pi * h),
                         self.bc / w + np.angle(sc) / 2 * m_c / (2 * np.pi * w)])

    def _up(self, a: np.ndarray, maps, win, interp) -> np.ndarray:
        y0, y1, x0, x1 = win
        return cv2.remap(a, maps[0][y0:y1, x0:x1], maps[1][y0:y1, x0:x1], interp, borderMode=cv2.BORDER_WRAP)


def _row_width_frac(phase: np.ndarray, grey: np.ndarray, level: float, nbins: int = 32) -> float:
    """Share of the period over which the mean grey profile across the rows lies below
    ``min + level * (max - min)``."""
    b = ((phase + np.pi) / (2 * np.pi) * nbins).astype(np.int64) % nbins
    s = np.bincount(b, weights=grey, minlength=nbins)
    n = np.bincount(b, minlength=nbins)
    full = n > 0  # a pattern aligned with the pixel grid, of a whole-pixel period, fills only some bins
    if full.sum() < 4:
        return 0.45
    prof = np.interp(np.arange(nbins), np.flatnonzero(full), s[full] / n[full], period=nbins)
    prof = (np.roll(prof, 1) + 2 * prof + np.roll(prof, -1)) / 4
    lo, hi = prof.min(), prof.max()
    if not hi > lo:
        return 0.45
    return float(np.count_nonzero(prof < lo + level * (hi - lo)) / nbins)


def _trace_rows(band_fn: "_Band", z: np.ndarray, orr: np.ndarray, occ: np.ndarray, shape: tuple[int, int],
                win0: tuple[int, int], k: np.ndarray, offset: tuple[int, int], min_len_px: float,
                bin_px: float) -> list[tuple[int, np.ndarray]]:
    """Row centrelines (index, (K, 2) row/col points) through the dark half-period bands of one direction.

    ``z`` is the band-pass response at the measured pixels (orr, occ) of a
    window of the crop (its top-left ``win0``).  Every band pixel votes for
    its centreline point, a step along the local phase gradient (the local
    row normal) by the phase distance from pi; the votes of one band are
    averaged in bins of ``bin_px`` along the row.  A bin whose votes spread
    across the row (a fork where two rows meet) is dropped.
    """
    dark = z.real < 0
    band = np.zeros(shape, np.uint8)
    band[orr[dark], occ[dark]] = 1
    n, lab = cv2.connectedComponents(band, connectivity=4)
    if n <= 1:
        return []
    rr, cc, zd = orr[dark], occ[dark], z[dark]
    kf = band_fn.kfield_low()
    kr = band_fn.gather(kf[0], rr + win0[0], cc + win0[1])
    kc = band_fn.gather(kf[1], rr + win0[0], cc + win0[1])
    f0 = float(np.hypot(*k))
    nrm = k / f0  # unit normal to the rows (row, col)
    along = np.array([-nrm[1], nrm[0]])
    kk = kr * kr + kc * kc
    ok = (kk > (0.5 * f0) ** 2) & (kk < (2.0 * f0) ** 2)
    rr, cc, kr, kc, kk, zd = rr[ok], cc[ok], kr[ok], kc[ok], kk[ok], zd[ok]
    delta = np.angle(-zd)  # radians from the row centre (phase pi)
    step = delta / (2 * np.pi) / kk
    pr = rr - step * kr
    pc = cc - step * kc
    offset = (offset[0] + win0[0], offset[1] + win0[1])
    t = pr * along[0] + pc * along[1]
    u = pr * nrm[0] + pc * nrm[1]
    tb = np.floor(t / bin_px).astype(np.int64)
    tb -= tb.min() if len(tb) else 0
    nb = int(tb.max()) + 1 if len(tb) else 1
    key = lab[rr, cc].astype(np.int64) * nb + tb
    size = n * nb
    if size <= 8 * len(key) + 1024:  # bins by counting (no sort)
        counts = np.bincount(key, minlength=size)
        uniq = np.flatnonzero(counts)
        sums = [np.bincount(key, v, minlength=size)[uniq] for v in (pr, pc, u, u * u)]
        counts = counts[uniq]
    else:
        uniq, inv, counts = np.unique(key, return_inverse=True, return_counts=True)
        sums = [np.bincount(inv, v) for v in (pr, pc, u, u * u)]
    sr, sc, su, su2 = (v / counts for v in sums)
    spread = np.sqrt(np.maximum(su2 - su * su, 0))
    good = (spread < 0.2 / f0) & (counts >= 2)
    comp, tbin = uniq // nb, uniq % nb
    comp, tbin, sr, sc = comp[good], tbin[good], sr[good], sc[good]
    if len(comp) < 2:
        return []
    # a run of bins of one band with no gap over 3 bins is one polyline piece
    brk = (np.diff(comp) != 0) | (np.diff(tbin) > 3)
    cut = np.flatnonzero(brk) + 1
    step_len = np.where(brk, 0.0, np.hypot(np.diff(sr), np.diff(sc)))
    starts = np.concatenate([[0], cut])
    ends = np.concatenate([cut, [len(comp)]])
    csum = np.concatenate([[0.0], np.cumsum(step_len)])
    lengths = csum[ends - 1] - csum[starts]  # along each piece (its breaks excluded)
    pts = np.column_stack([sr, sc])
    keep = (ends - starts >= 2) & (lengths >= min_len_px)
    pieces = [pts[a:b] for a, b, k in zip(starts, ends, keep) if k]
    if not pieces:
        return []
    # number rows across the block: one period apart
    u_all = pts @ nrm
    us = [float(u_all[a:b].mean()) for a, b, k in zip(starts, ends, keep) if k]
    u0 = min(us)
    out = [(int(round((ui - u0) * f0)), p + np.array(offset, float)) for ui, p in zip(us, pieces)]
    out.sort(key=lambda x: (x[0], float(x[1][0] @ along)))
    return out


def _corridors(rows: list[tuple[int, np.ndarray]], k: np.ndarray, bin_px: float,
               max_gap_px: float | None = None) -> list[tuple[int, np.ndarray]]:
    """Mid-lines between rows of adjacent index, over the stretches where both exist.

    A row's pieces less than ``max_gap_px`` apart (default 4 m) count as one
    stretch (a few missing vines); a longer gap (a track between two
    parcels) ends the corridor, and another starts past it.
    """
    f0 = float(np.hypot(*k))
    nrm = k / f0
    along = np.array([-nrm[1], nrm[0]])
    max_gap = 4 * bin_px if max_gap_px is None else max_gap_px
    by_index: dict[int, list[np.ndarray]] = {}
    for i, p in rows:
        by_index.setdefault(i, []).append(p)
    curves, spans = {}, {}
    for idx, ps in by_index.items():
        p = np.vstack(ps)
        t = p @ along
        o = np.argsort(t)
        curves[idx] = (t[o], p[o])
        iv = sorted((float((q @ along).min()), float((q @ along).max())) for q in ps)
        merged = [list(iv[0])]
        for lo, hi in iv[1:]:
            if lo - merged[-1][1] <= max_gap:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        spans[idx] = merged
    out = []
    for i in sorted(by_index):
        if i + 1 not in by_index:
            continue
        ta, pa = curves[i]
        tb, pb = curves[i + 1]
        for la, ha in spans[i]:
            for lb, hb in spans[i + 1]:
                lo, hi = max(la, lb), min(ha, hb)
                if hi - lo < 2 * bin_px:
                    continue
                ts = np.append(np.arange(lo, hi, bin_px), hi)
                a = np.column_stack([np.interp(ts, ta, pa[:, 0]), np.interp(ts, ta, pa[:, 1])])
                b = np.column_stack([np.interp(ts, tb, pb[:, 0]), np.interp(ts, tb, pb[:, 1])])
                # the two rows must stay about one period apart (no corridor across a gap of several rows)
                gap = float(np.abs((b - a) @ nrm).mean()) * f0
                if gap > 1.5 or gap < 0.5:
                    continue
                out.append((i, 0.5 * (a + b)))
    return out


@dataclass
class _Block:
    peaks: tuple[int, ...]
    low_mask: np.ndarray  # on the decimated grid


def _low_grid(h: int, w: int, peaks: list[_Peak], opts: RowOptions) -> tuple[int, int]:
    """Size of the decimated grid that holds every peak's band-pass window (at least 3 sigma each side)."""
    f0 = max(p.freq for p in peaks)
    half = 3.0 * f0 * max(opts.radial_sigma, math.radians(opts.angular_sigma_deg)) + 1.0 / min(h, w)
    m_r = min(h, sfft.next_fast_len(int(math.ceil(2 * half * h)) + 2))
    m_c = min(w, sfft.next_fast_len(int(math.ceil(2 * half * w)) + 2))
    return m_r, m_c


def _resample_maps(h: int, w: int, m: tuple[int, int]):
    """cv2.remap maps from crop pixels to decimated-grid positions (sample i sits at crop pixel i * h / m_r)."""
    mx = np.broadcast_to((np.arange(w, dtype=np.float32) * np.float32(m[1] / w))[None, :], (h, w))
    my = np.broadcast_to((np.arange(h, dtype=np.float32) * np.float32(m[0] / h))[:, None], (h, w))
    return np.ascontiguousarray(mx), np.ascontiguousarray(my)


def _measure_segment(grey: np.ndarray, mask: np.ndarray, res: float, opts: RowOptions, n_jobs: int, seeds=()):
    """Spectrum peaks, decimated band-passes and per-pixel pattern of one vineyard component (a crop).

    Returns None when the spectrum has no peak, else (peaks, bands, m, periodicity, blocks): the
    periodicity of each peak on the decimated grid (band amplitude over local contrast, about 1 for
    a pure sinusoid) and the blocks (sub-parcels) of one pattern signature.
    """
    h, w = mask.shape
    fmin, fmax = res / opts.max_spacing, res / opts.min_spacing
    g = grey.astype(np.float32)
    mean = float(g[mask].mean())
    # taper over 2 m at the parcel edge and at the crop's border (the FFT wraps round)
    padded = cv2.copyMakeBorder(mask.astype(np.uint8), 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    dist = cv2.distanceTransform(padded, cv2.DIST_L2, 5)[1:-1, 1:-1]
    taper = np.clip(dist / np.float32(2.0 / res), 0, 1)
    x = (g - np.float32(mean)) * taper
    F = sfft.fft2(x, workers=n_jobs)
    # peaks are searched in the block of the spectrum that holds the annulus, ordered by frequency
    a_r = min((h - 1) // 2, int(math.ceil(fmax * h)) + 3)
    a_c = min((w - 1) // 2, int(math.ceil(fmax * w)) + 3)
    Fb = F[np.ix_(np.arange(-a_r, a_r + 1) % h, np.arange(-a_c, a_c + 1) % w)]
    power = Fb.real ** 2 + Fb.imag ** 2
    peaks = _find_peaks(power, np.arange(-a_r, a_r + 1) / h, np.arange(-a_c, a_c + 1) / w, fmin, fmax, opts, seeds)
    if not peaks:
        return None
    m = _low_grid(h, w, peaks, opts)
    bands = [_Band(F, p.k, m, opts, n_jobs) for p in peaks]
    # local contrast on the decimated grid: variance of x over about one period
    period = 1.0 / max(p.freq for p in peaks)
    sig_low = period * m[0] / h
    x_low = cv2.resize(x, (m[1], m[0]), interpolation=cv2.INTER_AREA)
    x2_low = cv2.resize(x * x, (m[1], m[0]), interpolation=cv2.INTER_AREA)
    mu = cv2.GaussianBlur(x_low, (0, 0), sig_low)
    var = cv2.GaussianBlur(x2_low, (0, 0), sig_low) - mu * mu
    scale = np.sqrt(np.maximum(var, 1.0))
    per = np.stack([cv2.GaussianBlur(np.abs(b.low), (0, 0), sig_low) for b in bands])
    per *= np.float32(math.sqrt(2)) / scale
    mask_low = cv2.resize(mask.astype(np.float32), (m[1], m[0]), interpolation=cv2.INTER_AREA) >= 0.5
    wide = np.stack([cv2.GaussianBlur(p, (0, 0), 4.0 / res * m[0] / h) for p in per])
    return peaks, bands, m, per, wide, mask_low, taper


def _blocks(peaks: list[_Peak], wide: np.ndarray, mask_low: np.ndarray, grids: set, min_cells: int,
            partner: float) -> list[_Block]:
    """Blocks of one pattern signature on the decimated grid: the most periodic peak over ~4 m, plus
    its grid partner where that pair was found to be a grid and the partner is present."""
    top = wide.argmax(0)
    sig = top.astype(np.int32) * 8 + 7  # 7: no partner
    for i, j in sorted(grids):
        cells = (top == i) & (wide[j] >= partner * wide[i]) & (sig % 8 == 7)
        sig = np.where(cells, i * 8 + j, sig)
    sig = np.where(mask_low, sig, -1)
    vals, counts = np.unique(sig[mask_low], return_counts=True)
    blocks: list[_Block] = []
    for v in vals[np.argsort(counts, kind="stable")[::-1]]:
        n, lab, stats, _ = cv2.connectedComponentsWithStats((sig == v).astype(np.uint8), connectivity=8)
        for c in range(1, n):
            if stats[c, cv2.CC_STAT_AREA] >= min_cells:
                i, j = divmod(int(v), 8)
                blocks.append(_Block((i,) if j == 7 else (i, j), lab == c))
    if not blocks and len(vals):
        i, j = divmod(int(vals[np.argmax(counts)]), 8)
        blocks = [_Block((i,) if j == 7 else (i, j), mask_low.copy())]
    return blocks


def _profile_contrast(cosph: np.ndarray, sinph: np.ndarray, grey: np.ndarray, nbins: int = 16) -> float:
    """Max - min of the mean grey over phase bins (a measure of the pattern's contrast)."""
    ph = np.arctan2(sinph, cosph)
    b = ((ph + np.pi) / (2 * np.pi) * nbins).astype(np.int64) % nbins
    n = np.bincount(b, minlength=nbins)
    full = n >= 5  # phases of a pattern aligned with the pixel grid fill only some bins
    if full.sum() < nbins // 2:
        return 0.0
    prof = np.bincount(b, grey, minlength=nbins)[full] / n[full]
    return float(prof.max() - prof.min())


def _block_labels(blocks: list[_Block], shape_low: tuple[int, int], maps) -> np.ndarray:
    """Full-resolution block index (1-based; 0 none) of every crop pixel: nearest decimated cell,
    and cells of no block take the nearest block."""
    idx = np.zeros(shape_low, np.int32)
    for bi, b in enumerate(blocks):
        idx[b.low_mask] = bi + 1
    if (idx == 0).any() and (idx > 0).any():
        from scipy import ndimage  # here: the default map imports this module for its periodicity cue only

        _, (ir, ic) = ndimage.distance_transform_edt(idx == 0, return_indices=True)
        idx = idx[ir, ic]
    return cv2.remap(idx.astype(np.float32), maps[0], maps[1], cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_REPLICATE).astype(np.int32)


def _window(low_mask: np.ndarray, shape: tuple[int, int], m: tuple[int, int]) -> tuple[int, int, int, int]:
    """Full-resolution window (y0, y1, x0, x1) of the crop that holds a block of the decimated grid."""
    h, w = shape
    rows, cols = np.flatnonzero(low_mask.any(1)), np.flatnonzero(low_mask.any(0))
    sy, sx = h / m[0], w / m[1]
    y0 = max(0, int(math.floor((rows[0] - 1) * sy)) - 1)
    y1 = min(h, int(math.ceil((rows[-1] + 1) * sy)) + 2)
    x0 = max(0, int(math.floor((cols[0] - 1) * sx)) - 1)
    x1 = min(w, int(math.ceil((cols[-1] + 1) * sx)) + 2)
    return y0, y1, x0, x1


def _sample(n: int, k: int) -> np.ndarray | slice:
    """At most *k* of *n* indices, drawn at random with a fixed seed (a regular stride could alias
    with the row period and bias a phase profile); all of them when n <= k."""
    if n <= k:
        return slice(None)
    return np.sort(np.random.default_rng(0).choice(n, k, replace=False))


def _grid_pairs(peaks, bands, per, wide, mask_low, mask, maps, gf, opts: RowOptions) -> set:
    """Pairs (i, j) of peaks 50-95 degrees apart that form a grid: where j is present beside i, the
    gaps between the plants along the rows of i are about as bright as the inter-rows (goblet
    bushes), rather than the canopy running on (trellis)."""
    top = wide.argmax(0)
    grids = set()
    for i, pi_ in enumerate(peaks):
        for j, pj_ in enumerate(peaks):
            if i == j or not math.radians(50) <= _angle_diff(pi_.angle, pj_.angle) <= math.radians(95):
                continue
            cells = mask_low & (top == i) & (wide[j] >= opts.grid_partner * wide[i]) & (per[i] >= opts.min_periodicity)
            if cells.sum() < 4:
                continue
            win = _window(cells, mask.shape, mask_low.shape)
            y0, y1, x0, x1 = win
            here = bands[i]._up(cells.astype(np.uint8), maps, win, cv2.INTER_NEAREST).astype(bool)
            here &= mask[y0:y1, x0:x1]
            rr_, cc_ = np.nonzero(here)
            if len(rr_) < 200:
                continue
            sl = _sample(len(rr_), 20000)
            rr_, cc_ = rr_[sl], cc_[sl]
            rr_, cc_ = rr_ + y0, cc_ + x0
            zi, zj = bands[i].response_at(rr_, cc_), bands[j].response_at(rr_, cc_)
            g = gf[rr_, cc_]
            across = _profile_contrast(zi.real, zi.imag, g)
            inrow = zi.real < -0.5 * np.abs(zi)
            along = _profile_contrast(zj.real[inrow], zj.imag[inrow], g[inrow])
            if across > 0 and along >= opts.grid_gaps * across:
                grids.add((i, j))
    return grids


def detect_rows(image: np.ndarray, vineyard: np.ndarray, grid: np.ndarray, *, resolution: float,
                options: RowOptions | None = None, n_jobs: int | None = None,
                valid: np.ndarray | None = None) -> RowResult:
    """Find vine rows inside the vineyard of a tile and write them into its occupancy grid.

    Parameters
    ----------
    image : (H, W, 3) uint8
        The RGB tile.
    vineyard : (H, W) bool
        Vineyard pixels (e.g. the occupied cells of the 2-class map).
    grid : (H, W) int8
        The occupancy grid to refine (-1 unknown, 0 free, 100 occupied).
        Cells change only inside vineyard blocks: the given vineyard, the
        unknown cells, and (with ``options.periodic_cue``, the default)
        wherever 32 m windows show a vine-row periodicity, so rows that the
        colour model missed become rows in the map too.
    resolution : float
        Metres per pixel.
    options : RowOptions
        Settings; the defaults suit 0.2-0.5 m imagery of trellised and goblet
        vineyards.
    n_jobs : int
        FFT threads (default: every CPU).
    valid : (H, W) bool
        Pixels with data; cells outside it never change.

    Returns
    -------
    RowResult
        The refined grid, the blocks (parcels) with their pattern, the row
        and corridor lines in pixel coordinates, and the block label image.
    """
    from .descriptors import rgb_to_gray
    from .segment import default_jobs

    opts = options or RowOptions()
    res = float(resolution)
    if not (math.isfinite(res) and res > 0):
        raise UsageError(f"resolution == {resolution!r}, must be a finite number > 0")
    vineyard = np.asarray(vineyard, bool)
    grid = np.asarray(grid, np.int8)
    if vineyard.shape != grid.shape or image.shape[:2] != grid.shape:
        raise UsageError(f"image {image.shape[:2]}, vineyard {vineyard.shape} and grid {grid.shape} differ in size")
    if opts.min_spacing / res < 3:
        raise UsageError(f"rows {opts.min_spacing} m apart are not resolvable at {res:g} m/px")
    n_jobs = default_jobs() if n_jobs is None else int(n_jobs)
    H, W = grid.shape
    out = grid.copy()
    measured_all = np.zeros((H, W), bool)
    labels_all = np.zeros((H, W), np.int32)
    grey_full = rgb_to_gray(image)
    candidate = vineyard | (grid == UNKNOWN)
    seeds = []
    if opts.periodic_cue:
        cells, seeds = periodic_windows(grey_full, res, opts, n_jobs)
        candidate |= cells
    if valid is not None:
        valid = np.asarray(valid, bool)
        candidate &= valid
        vineyard = vineyard & valid
    n, lab, stats, _ = cv2.connectedComponentsWithStats(candidate.astype(np.uint8), connectivity=8)
    seeds_of: dict[int, list] = {}
    for y0, x0, y1, x1, k, strength in sorted(seeds, key=lambda s: -s[5]):
        sid = int(lab[(y0 + y1) // 2, (x0 + x1) // 2])
        ks = seeds_of.setdefault(sid, [])
        if not any(abs(k[0] - q[0]) < 0.6 / 128 and abs(k[1] - q[1]) < 0.6 / 128 for q in ks):
            ks.append(k)
    min_px = opts.min_parcel_area / (res * res)
    margin = int(math.ceil(2 * opts.max_spacing / res)) + 4
    parcels: list[Parcel] = []
    lines: list[RowLine] = []
    bin_px = 1.0 / res
    for seg_id in range(1, n):
        if stats[seg_id, cv2.CC_STAT_AREA] < min_px:
            continue
        x0, y0, bw, bh = (int(v) for v in stats[seg_id, :4])
        r0, c0 = max(0, y0 - margin), max(0, x0 - margin)
        r1, c1 = min(H, y0 + bh + margin), min(W, x0 + bw + margin)
        mask = lab[r0:r1, c0:c1] == seg_id
        vin = vineyard[r0:r1, c0:c1] & mask
        grey = grey_full[r0:r1, c0:c1]
        found = _measure_segment(grey, mask, res, opts, n_jobs, seeds_of.get(seg_id, ())[:opts.max_directions])
        if found is None:
            if not vin.any():
                continue
            mask = vin
            pid = len(parcels) + 1
            parcels.append(Parcel(pid, seg_id, "unclear", (r0, c0, r1, c1), mask))
            labels_all[r0:r1, c0:c1][mask] = pid
            continue
        peaks, bands, m, per, wide, mask_low, taper = found
        h, w = mask.shape
        maps = _resample_maps(h, w, m)
        gf = grey.astype(np.float32)
        sub_out = out[r0:r1, c0:c1]
        grids = _grid_pairs(peaks, bands, per, wide, mask_low, mask, maps, gf, opts)
        cell_m2 = (h / m[0]) * (w / m[1]) * res * res
        blocks = _blocks(peaks, wide, mask_low, grids, max(1, int(0.5 * opts.min_parcel_area / cell_m2)),
                         opts.grid_partner)
        if not blocks:  # a component too thin for the decimated grid
            if vin.any():
                pid = len(parcels) + 1
                parcels.append(Parcel(pid, seg_id, "unclear", (r0, c0, r1, c1), vin))
                labels_all[r0:r1, c0:c1][vin] = pid
            continue
        block_of = _block_labels(blocks, m, maps)
        unclear = np.zeros((h, w), bool)  # vineyard of the blocks whose pattern is not measured
        levels = []  # (row grey, inter-row grey) of the measured blocks
        comp_measured = np.zeros((h, w), bool)
        for bi, blk in enumerate(blocks, start=1):
            win = _window(blk.low_mask, (h, w), m)
            y0, y1, x0, x1 = win
            bmask = mask[y0:y1, x0:x1] & (block_of[y0:y1, x0:x1] == bi)
            if not bmask.any():
                continue
            br_, bc_ = np.nonzero(bmask)
            p_main = bands[blk.peaks[0]].gather(per[blk.peaks[0]], br_ + y0, bc_ + x0)
            # measured: periodic (band amplitude against local contrast)
            good = p_main >= opts.min_periodicity
            ok = np.zeros_like(bmask)
            ok[br_[good], bc_[good]] = True
            vin_w = vin[y0:y1, x0:x1]
            # the parcel: the given vineyard and wherever its rows are measured
            pmask = (bmask & vin_w) | ok
            share = float(ok.sum()) / float(max(1, pmask.sum()))
            measured_enough = share >= opts.min_measured and ok.sum() >= min_px / 4
            if not measured_enough:
                # not measured: joins the component's one "unclear" parcel, if it is vineyard at all
                unclear[y0:y1, x0:x1] |= bmask & vin_w
                continue
            pid = len(parcels) + 1
            labels_all[r0 + y0:r0 + y1, c0 + x0:c0 + x1][pmask] = pid
            parcel = Parcel(pid, seg_id, "unclear", (r0 + y0, c0 + x0, r0 + y1, c0 + x1), pmask)
            parcel.measured_share = share
            parcels.append(parcel)
            orr, occ = np.nonzero(ok)
            gw = gf[y0:y1, x0:x1]
            gv = gw[orr, occ]
            directions = []
            for pi in blk.peaks:
                z = bands[pi].response_at(orr + y0, occ + x0)
                kf = bands[pi].kfield_low()
                wts = np.abs(z)
                kmean = bands[pi].mean_frequency(blk.low_mask & (per[blk.peaks[0]] >= opts.min_periodicity))
                if kmean is None or not np.all(np.isfinite(kmean)) or not 0.5 * peaks[pi].freq < np.hypot(*kmean) < 2 * peaks[pi].freq:
                    kmean = peaks[pi].k
                period = 1.0 / float(np.hypot(*kmean))
                cosph = z.real / np.maximum(wts, 1e-12)
                if opts.row_width is not None:
                    wfrac = opts.row_width / (period * res)
                    if wfrac > 0.9:
                        log.warning("--row-width %.2f m is over 90 %% of the %.2f m row spacing measured in "
                                    "parcel %d; its corridors are kept %.2f m wide", opts.row_width,
                                    period * res, len(parcels), 0.1 * period * res)
                        wfrac = 0.9
                else:
                    sl = _sample(len(z), 50000)
                    wfrac = min(0.6, max(0.2, _row_width_frac(np.angle(z[sl]), gv[sl], opts.width_level)))
                directions.append((pi, kmean, period, wfrac, cosph, z, kf))
            # occupied: within the row band of every direction (grids: the bushes)
            occ_band = np.ones(len(orr), bool)
            for pi, kmean, period, wfrac, cosph, _, _ in directions:
                occ_band &= cosph <= -math.cos(math.pi * wfrac)
            sub = sub_out[y0:y1, x0:x1]
            sub[orr, occ] = np.where(occ_band, OCCUPIED, FREE).astype(np.int8)
            measured_all[r0 + y0:r0 + y1, c0 + x0:c0 + x1] |= ok
            comp_measured[y0:y1, x0:x1] |= ok
            cosph = directions[0][4]
            dark, light = cosph < -0.7, cosph > 0.7
            if dark.any() and light.any():
                levels.append((float(gv[dark].mean()), float(gv[light].mean()), int(ok.sum())))
            k0, p0, w0 = directions[0][1:4]
            parcel.pattern = "grid" if len(directions) == 2 else "rows"
            parcel.azimuth_deg = azimuth_deg(*k0)
            parcel.spacing_m = p0 * res
            parcel.row_width_m = w0 * p0 * res
            prom = min(peaks[p].prominence for p in blk.peaks)
            parcel.confidence = float(min(1.0, share) * min(1.0, math.log10(prom / opts.min_prominence + 1)))
            if len(directions) == 2:
                parcel.azimuth2_deg = azimuth_deg(*directions[1][1])
                parcel.spacing2_m = directions[1][2] * res
            # centrelines are traced where the spectrum is untapered (over 2 m inside the component's edge)
            inner = taper[y0:y1, x0:x1][orr, occ] >= 1
            for d_i, (pi, kmean, period, wfrac, cosph, z, kf) in enumerate(directions, start=1):
                traced = _trace_rows(bands[pi], z[inner], orr[inner], occ[inner], ok.shape, (y0, x0), kmean, (r0, c0),
                                     3.0 / res, bin_px)
                for idx, pts in traced:
                    lines.append(RowLine("row", pid, idx, pts, d_i))
                for idx, pts in _corridors(traced, kmean, bin_px):
                    lines.append(RowLine("corridor", pid, idx, pts, d_i))
        if opts.bare_ground and levels:
            # unmeasured vineyard of a component with measured rows, as bright as their inter-rows, is bare
            # ground (headlands, missing vines): free
            wts = np.array([n for _, _, n in levels], float)
            lo = float(np.average([a for a, _, _ in levels], weights=wts))
            hi = float(np.average([b for _, b, _ in levels], weights=wts))
            if hi > lo:
                blur = cv2.GaussianBlur(gf, (0, 0), 0.5 / peaks[0].freq)
                # measured cells within two periods of the pattern's end too: the band-pass rings on for a
                # period or two past the end of a planting, into the headland
                edge = cv2.distanceTransform(comp_measured.astype(np.uint8), cv2.DIST_L2, 3) <= 2.0 / peaks[0].freq
                bare = (vin | comp_measured) & (~comp_measured | edge) & (blur >= lo + 0.75 * (hi - lo))
                sub_out[bare & (sub_out > 0)] = FREE
        if unclear.any():
            pid = len(parcels) + 1
            ys, xs = np.nonzero(unclear)
            box = (ys.min(), ys.max() + 1, xs.min(), xs.max() + 1)
            labels_all[r0:r1, c0:c1][unclear & (labels_all[r0:r1, c0:c1] == 0)] = pid
            parcels.append(Parcel(pid, seg_id, "unclear", (r0 + box[0], c0 + box[2], r0 + box[1], c0 + box[3]),
                                  unclear[box[0]:box[1], box[2]:box[3]]))
    lines = _trim_corridors(lines, out, res, opts.corridor_clearance)
    return RowResult(out, parcels, lines, labels_all, measured_all)


def _trim_corridors(lines: list[RowLine], grid: np.ndarray, res: float, clearance_m: float) -> list[RowLine]:
    """Fit the lines to the final grid: rows end at their last occupied cell; each corridor's entry and
    exit move inwards (by up to a quarter of its length) to the first point at least ``clearance_m`` from
    any cell that is not free, so the waypoints are drivable."""
    if not lines:
        return lines
    dist = cv2.distanceTransform((grid == FREE).astype(np.uint8), cv2.DIST_L2, 5)
    need = clearance_m / res + 0.5
    H, W = grid.shape
    occupied = cv2.dilate((grid == OCCUPIED).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    # the cells under every line's points, in one pass
    allp = np.vstack([ln.points for ln in lines])
    r = np.clip(np.rint(allp[:, 0]).astype(np.int64), 0, H - 1)
    c = np.clip(np.rint(allp[:, 1]).astype(np.int64), 0, W - 1)
    on_occ = occupied[r, c]
    clear = dist[r, c] >= need
    bounds = np.cumsum([0] + [len(ln.points) for ln in lines])
    out = []
    for ln, s0, s1 in zip(lines, bounds[:-1], bounds[1:]):
        if ln.kind != "corridor":
            # a row ends where its cells stop being occupied (bare ground past the end of a planting)
            on = np.flatnonzero(on_occ[s0:s1])
            if len(on) >= 2 and on[-1] > on[0]:
                out.append(RowLine(ln.kind, ln.parcel, ln.index, ln.points[on[0]:on[-1] + 1], ln.direction))
            continue
        p = ln.points
        good = clear[s0:s1]
        q = len(p) // 4
        head = np.flatnonzero(good[: q + 1])
        tail = np.flatnonzero(good[len(p) - 1 - q:])
        a = int(head[0]) if len(head) else 0
        b = len(p) - 1 - q + int(tail[-1]) if len(tail) else len(p) - 1
        if b - a >= 1:
            p = p[a:b + 1]
        out.append(RowLine(ln.kind, ln.parcel, ln.index, p, ln.direction))
    return out


# --------------------------------------------------------------------------- scoring against hand-drawn rows
def _number(v) -> bool:
    if not isinstance(v, (int, float)) or isinstance(v, bool):
        return False
    try:
        return math.isfinite(v)
    except OverflowError:  # a 400-digit integer: no coordinate
        return False


def read_rows_truth(path) -> dict:
    """Read a ``NAME.rows.json`` file of hand-drawn row centrelines (format: ``$VINEMAP_DATA/README.md``).

    Raises
    ------
    VinemapError
        The file is unreadable, not JSON, or a parcel entry is malformed (the message names it).
    """
    import json
    from pathlib import Path

    from .errors import VinemapError

    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise VinemapError(f"{path}: cannot read the rows truth file ({exc.__class__.__name__})") from None
    except (json.JSONDecodeError, RecursionError) as exc:
        raise VinemapError(f"{path}: not valid JSON ({getattr(exc, 'msg', exc)})") from None
    except ValueError:  # an integer of more than 4300 digits (Python's int-from-text limit)
        raise VinemapError(f"{path}: not valid JSON (a number with too many digits)") from None
    parcels = doc.get("parcels") if isinstance(doc, dict) else None
    if not isinstance(parcels, list):
        raise VinemapError(f"{path}: expected an object with a 'parcels' list")
    for i, p in enumerate(parcels):
        where = f"{path}: parcels[{i}]"
        if not isinstance(p, dict) or p.get("pattern") not in ("rows", "grid", "unclear"):
            raise VinemapError(f"{where}: 'pattern' must be 'rows', 'grid' or 'unclear'")
        rows = p.get("rows", [])
        if not isinstance(rows, list):
            raise VinemapError(f"{where}: 'rows' must be a list of polylines")
        for j, r in enumerate(rows):
            ok = (isinstance(r, list) and len(r) >= 2
                  and all(isinstance(q, list) and len(q) == 2 and all(_number(v) for v in q) for q in r))
            if not ok:
                raise VinemapError(f"{where}.rows[{j}]: expected a list of at least two [x, y] points")
        ins = p.get("inside")
        if not (isinstance(ins, list) and len(ins) == 2 and all(_number(v) for v in ins)):
            raise VinemapError(f"{where}: 'inside' must be an [x, y] pixel")
        sp = p.get("spacing_m")
        if sp is not None and not (_number(sp) and sp > 0):
            shown = repr(sp) if len(repr(sp)) <= 40 else f"{repr(sp)[:20]}...({len(repr(sp))} characters)"
            raise VinemapError(f"{where}: 'spacing_m' == {shown}, must be a number > 0 (or absent)")
    return doc


def _resample(points_xy: np.ndarray, step: float) -> np.ndarray:
    """Points every *step* px along a polyline (both ends included)."""
    seg = np.diff(points_xy, axis=0)
    lens = np.hypot(seg[:, 0], seg[:, 1])
    s = np.concatenate([[0.0], np.cumsum(lens)])
    ts = np.append(np.arange(0.0, s[-1], step), s[-1])
    return np.column_stack([np.interp(ts, s, points_xy[:, 0]), np.interp(ts, s, points_xy[:, 1])])


def _midline(a: np.ndarray, b: np.ndarray, step: float) -> np.ndarray:
    """Mid-line of two adjacent polylines (x, y), over the stretch where each point of *a* projects inside *b*."""
    pa = _resample(a, step)
    pb = _resample(b, step / 4)
    d = ((pa[:, None, :] - pb[None, :, :]) ** 2).sum(-1)
    j = d.argmin(1)
    inside = (j > 0) & (j < len(pb) - 1)
    if inside.sum() < 2:
        return np.zeros((0, 2))
    return 0.5 * (pa[inside] + pb[j[inside]])


def _truth_direction(rows: list[np.ndarray]) -> tuple[float, np.ndarray]:
    """Azimuth (degrees from image up, clockwise) and unit direction (x, y) of hand-drawn rows."""
    pts = np.vstack([r - r.mean(0) for r in rows])
    _, _, vt = np.linalg.svd(pts, full_matrices=False)
    dx, dy = vt[0]
    return float(math.degrees(math.atan2(dx, -dy)) % 180.0), vt[0]


def score_rows(result: RowResult, truth: dict, *, resolution: float, robot_radius: float = 0.3,
               length_factor: float = 1.15, hit_radius: float = 0.5, mask: np.ndarray | None = None,
               min_parcel_area: float = 1000.0, grid: np.ndarray | None = None) -> dict:
    """Score a row-level map against hand-drawn row centrelines.

    Per labelled parcel (the detected block under the labelled rows, else under
    ``inside``): azimuth error (degrees; for a grid, the nearer of its two
    axes) and relative spacing error.  Pooled over all labelled rows:

    - ``row_hit``: share of centreline points (every 0.25 m) with an occupied
      cell centre within ``hit_radius`` (``"rows"`` parcels);
    - ``corridor_free``: share of points of the mid-lines between adjacent
      labelled rows whose cell is free;
    - ``corridor_passable``: share of those corridors where grid A* with
      ``robot_radius`` (unknown blocked) goes from one end of the mid-line to
      the other with a path at most ``length_factor`` times its length;
    - ``corridor_entered``: share of those corridors whose two ends both lie
      in the largest connected free area of the inflated map (a robot on the
      map's main free space can drive into them from either end).

    ``grid`` is the map planned on (default the row stage's own grid,
    ``result.grid``; ``vinemap build --rows`` writes the row grid inside the
    row parcels and the default map elsewhere).  With the label ``mask`` (1 = vineyard), ``pattern_area_share`` is the
    share of labelled vineyard parcels of at least ``min_parcel_area`` m²
    that lies in a block with a measured pattern (rows or grid).
    """
    res = float(resolution)
    grid = result.grid if grid is None else np.asarray(grid)
    if grid.shape != result.grid.shape:
        raise ValueError(f"grid has shape {grid.shape}, the row result {result.grid.shape}")
    H, W = grid.shape
    step = 0.25 / res
    occupied = grid > 0
    parcels_out = []
    hit_n = hit_k = free_n = free_k = 0
    corridors_n = corridors_ok = corridors_in = 0
    inflated = free_space(grid, robot_radius=robot_radius, resolution=res, unknown="obstacle")
    n_lab, comp, stats, _ = cv2.connectedComponentsWithStats(inflated.astype(np.uint8), connectivity=8,
                                                             ltype=cv2.CV_32S)
    main = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA])) if n_lab > 1 else -1
    rad = hit_radius / res
    offs = [(dr, dc) for dr in range(-int(rad) - 1, int(rad) + 2) for dc in range(-int(rad) - 1, int(rad) + 2)]
    for p in truth["parcels"]:
        rows = [np.asarray(r, float) for r in p.get("rows", [])]
        entry = {"id": p.get("id"), "group": p.get("group"), "pattern": p["pattern"],
                 "spacing_m": p.get("spacing_m")}
        if not rows:
            parcels_out.append(entry)
            continue
        az_t, _ = _truth_direction(rows)
        entry["azimuth_deg"] = round(az_t, 2)
        # the detected block under the labelled rows
        allp = np.vstack(rows)
        cols = np.round(allp[:, 0]).astype(np.int64)
        rws = np.round(allp[:, 1]).astype(np.int64)
        on = (cols >= 0) & (cols < W) & (rws >= 0) & (rws < H)
        ids = result.parcel_labels[rws[on], cols[on]]
        ids = ids[ids > 0]
        if len(ids) == 0:
            x, y = (int(round(v)) for v in p["inside"])
            ids = result.parcel_labels[y, x][None] if (0 <= y < H and 0 <= x < W) else np.zeros(0, np.int32)
            ids = ids[ids > 0]
        det = result.parcel(int(np.bincount(ids).argmax())) if len(ids) else None
        entry["detected"] = None if det is None else {"id": det.id, "pattern": det.pattern,
                                                      "azimuth_deg": det.azimuth_deg, "spacing_m": det.spacing_m,
                                                      "azimuth2_deg": det.azimuth2_deg, "spacing2_m": det.spacing2_m}
        az_err = sp_err = None
        if det is not None and det.pattern != "unclear":
            cands = [(det.azimuth_deg, det.spacing_m)]
            if det.azimuth2_deg is not None:
                cands.append((det.azimuth2_deg, det.spacing2_m))
            errs = [(min(abs(a - az_t) % 180, 180 - abs(a - az_t) % 180), s) for a, s in cands]
            e, s = min(errs)
            az_err = e
            if p.get("spacing_m"):
                sp_err = abs(s - p["spacing_m"]) / p["spacing_m"]
        entry["azimuth_error_deg"] = None if az_err is None else round(az_err, 3)
        entry["spacing_error"] = None if sp_err is None else round(sp_err, 4)
        # row hit (continuous rows only)
        if p["pattern"] == "rows":
            ph = pn = 0
            for r in rows:
                pts = _resample(r, step)
                for x, y in pts:
                    hit = False
                    ci, ri = int(round(x)), int(round(y))
                    for dr, dc in offs:
                        rr, cc = ri + dr, ci + dc
                        if 0 <= rr < H and 0 <= cc < W and occupied[rr, cc] and (rr - y) ** 2 + (cc - x) ** 2 <= rad * rad:
                            hit = True
                            break
                    ph += hit
                    pn += 1
            entry["row_hit"] = round(ph / pn, 4)
            hit_n += pn
            hit_k += ph
        # corridors between adjacent labelled rows
        cf_n = cf_k = cp_n = cp_k = ce_k = 0
        for a, b in zip(rows[:-1], rows[1:]):
            mid = _midline(a, b, step)
            if len(mid) < 2:
                continue
            ci = np.clip(np.round(mid[:, 0]).astype(int), 0, W - 1)
            ri = np.clip(np.round(mid[:, 1]).astype(int), 0, H - 1)
            cf_n += len(mid)
            cf_k += int(np.count_nonzero(grid[ri, ci] == FREE))
            length = float(np.hypot(*np.diff(mid, axis=0).T).sum())
            s, g = (int(ri[0]), int(ci[0])), (int(ri[-1]), int(ci[-1]))
            ok = bool(inflated[s] and inflated[g]) and passable(inflated, s, g, length, length_factor)[0]
            cp_n += 1
            cp_k += ok
            ce_k += bool(comp[s] == main and comp[g] == main)
        if cf_n:
            entry["corridor_free"] = round(cf_k / cf_n, 4)
            entry["corridor_passable"] = f"{cp_k}/{cp_n}"
            entry["corridor_entered"] = f"{ce_k}/{cp_n}"
        free_n += cf_n
        free_k += cf_k
        corridors_n += cp_n
        corridors_ok += cp_k
        corridors_in += ce_k
        parcels_out.append(entry)
    labelled = [e for e in parcels_out if e["pattern"] != "unclear" and "azimuth_deg" in e]
    az = [e.get("azimuth_error_deg") for e in labelled]
    # spacing: parcels whose truth gives one (an undetected parcel still counts as infinitely wrong)
    sp = [e.get("spacing_error") for e in labelled if e.get("spacing_m")]
    def median(v):  # an undetected parcel counts as an infinite error
        v = [math.inf if x is None else x for x in v]
        return None if not v else float(np.median(v))
    out = {
        "parcels": parcels_out,
        "n_parcels": len(az),
        "n_detected": sum(x is not None for x in az),
        "median_azimuth_error_deg": median(az),
        "median_spacing_error": median(sp),
        "row_hit": hit_k / hit_n if hit_n else None,
        "row_points": hit_n,
        "corridor_free": free_k / free_n if free_n else None,
        "corridor_points": free_n,
        "corridor_passable": corridors_ok / corridors_n if corridors_n else None,
        "corridor_entered": corridors_in / corridors_n if corridors_n else None,
        "corridors": corridors_n,
        "counts": {"row_hit": [hit_k, hit_n], "corridor_free": [free_k, free_n],
                   "corridor_passable": [corridors_ok, corridors_n], "corridor_entered": [corridors_in, corridors_n]},
    }
    if mask is not None:
        n, lab, stats, _ = cv2.connectedComponentsWithStats((np.asarray(mask) == 1).astype(np.uint8), connectivity=8)
        big = np.zeros(n, bool)
        big[1:] = stats[1:, cv2.CC_STAT_AREA] * res * res >= min_parcel_area
        sel = big[lab]
        measured_ids = np.zeros(int(result.parcel_labels.max()) + 1, bool)
        for p in result.parcels:
            measured_ids[p.id] = p.pattern != "unclear"
        in_pattern = measured_ids[result.parcel_labels]
        total = int(sel.sum())
        out["pattern_area"] = [int((sel & in_pattern).sum()), total]
        out["pattern_area_share"] = (sel & in_pattern).sum() / total if total else None
    return out
