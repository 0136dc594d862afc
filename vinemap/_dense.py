"""Numba kernels of the fast dense RBF path (see :mod:`vinemap.segment`).

A window histogram is a sum of one-hot vectors, so for a support vector ``s``
the dot product ``h . s`` is a box sum over the window of the image
``s[bin(pixel)]`` divided by the window's pixel count.  The kernels below keep
running box sums (vertical, carried from row to row, then horizontal) for a
block of ``k`` support vectors at once, and the exact squared norm
``||h||^2 = sum_b c_b^2 / n^2`` of every window while the window slides.
No histogram is ever formed.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, prange, types
from numba.extending import intrinsic

__all__ = ["init_vertical", "rbf_band", "sqnorm_work", "window_sqnorms", "lbp_code_lut", "lbp_8_2"]


@njit(nogil=True, cache=True)
def init_vertical(bins, table, row, win, V):
    """``V[x, :] = sum of table[bins[m, r, x], :]`` over the window rows of ``row``."""
    n_maps, H, W = bins.shape
    k = table.shape[1]
    lo = win // 2
    r_start = max(0, row - lo)
    r_stop = min(H, row - lo + win)
    V[:, :] = 0.0
    for r in range(r_start, r_stop):
        for m in range(n_maps):
            for x in range(W):
                b = bins[m, r, x]
                for j in range(k):
                    V[x, j] += table[b, j]


_LOG2E = np.float32(1.4426950408889634)
_LN2_HI = np.float32(0.693359375)
_LN2_LO = np.float32(-2.12194440e-4)
EXP_MIN = -87.0  # smallest exponent _exp_f32 takes: 2**n stays a normal float32

#: fastmath flags that leave every rounding as IEEE 754 prescribes, on any CPU: no 'contract' (a
#: multiply and an add fused into one FMA on CPUs that have it, not on others), no 'reassoc' (sums
#: regrouped to the CPU's vector width: 4, 8 or 16 lanes), no 'arcp' / 'afn' (approximate division
#: and functions).  What remains only assumes finite values and ignores the sign of zero.
_SAME_BYTES = {"nnan", "ninf", "nsz"}

#: lanes of the kernels' sums: each lane adds every 16th term in order, and the lanes are added in a
#: fixed tree (:func:`_tree_sum`), so a sum is the same whatever vector width the CPU has
LANES = 16


@intrinsic
def _bits_to_f32(typingctx, x):
    """The low 32 bits of an integer reinterpreted as a float32 (one bitcast, vectorisable)."""
    if not isinstance(x, types.Integer):
        return None
    sig = types.float32(x)

    def codegen(context, builder, signature, args):
        v = args[0]
        if signature.args[0].bitwidth != 32:
            v = builder.trunc(v, ir.IntType(32)) if signature.args[0].bitwidth > 32 \
                else builder.zext(v, ir.IntType(32))
        return builder.bitcast(v, ir.FloatType())

    return sig, codegen


@intrinsic
def _fma(typingctx, a, b, c):
    """``a * b + c`` in float32 with one rounding (IEEE 754 fusedMultiplyAdd, LLVM's ``llvm.fma``).

    Exact by definition, so the same on every CPU: one instruction where the
    CPU has FMA (every x86-64 since 2013), a correctly rounded library call
    on the others.  The kernels write every fused multiply-add they want as
    this call, because :data:`_SAME_BYTES` forbids the compiler to fuse.
    """
    if not all(isinstance(t, types.Float) for t in (a, b, c)):
        return None
    sig = types.float32(types.float32, types.float32, types.float32)

    def codegen(context, builder, signature, args):
        args = [context.cast(builder, v, t, types.float32) for v, t in zip(args, signature.args)]
        fn = builder.module.declare_intrinsic("llvm.fma", [ir.FloatType()] * 3)
        return builder.call(fn, args)

    return sig, codegen


@njit(inline="always", fastmath=_SAME_BYTES)
def _exp_f32(t):
    """``exp(t)`` in float32 for ``EXP_MIN <= t <= 88``, relative error about 1e-7.

    Range reduction ``t = n ln2 + q``, ``|q| <= ln2 / 2`` (Cody-Waite: ``ln2``
    in two parts), a degree-6 Taylor polynomial in ``q`` and ``2**n`` built
    from its IEEE bits: only fused multiply-adds (:func:`_fma`), multiplies
    and bit operations, so loops over it vectorise and give the same bits on
    any CPU.  Outside that range the result is meaningless (2**n wraps to 0,
    inf or NaN bits): callers clip ``t`` or guarantee the range.
    """
    n = np.floor(_fma(t, _LOG2E, np.float32(0.5)))
    q = _fma(-n, _LN2_LO, _fma(-n, _LN2_HI, t))
    p = _fma(q, np.float32(1.0 / 720.0), np.float32(1.0 / 120.0))
    p = _fma(q, p, np.float32(1.0 / 24.0))
    p = _fma(q, p, np.float32(1.0 / 6.0))
    p = _fma(q, p, np.float32(0.5))
    p = _fma(q, p, np.float32(1.0))
    p = _fma(q, p, np.float32(1.0))
    return p * _bits_to_f32((np.int32(n) + np.int32(127)) << np.int32(23))


@njit(inline="always")
def _window_scale(H, W, r, x, win, scale):
    """``scale / n`` as float32, ``n`` the pixel count of the (clipped) window of ``(r, x)``."""
    lo = win // 2
    nr = min(H, r - lo + win) - max(0, r - lo)
    nc = min(W, x - lo + win) - max(0, x - lo)
    return np.float32(scale / (nr * nc))


@njit(inline="always", fastmath=_SAME_BYTES)
def _tree_sum(t):
    """The sum of ``t`` (length a multiple of :data:`LANES`) in one fixed order; ``t`` is overwritten.

    The upper part is folded onto the lower (``t[i] += t[h + i]``, ``h`` a
    multiple of 16 at least half the length) until 16 values remain, which are
    added in a pairwise tree.  Every fold is an elementwise loop, so it
    vectorises at any width and gives the same bits on any CPU.
    """
    m = t.shape[0]
    while m > LANES:
        h = ((m // LANES + 1) // 2) * LANES
        for i in range(m - h):
            t[i] += t[h + i]
        m = h
    return (((t[0] + t[1]) + (t[2] + t[3])) + ((t[4] + t[5]) + (t[6] + t[7]))) + \
        (((t[8] + t[9]) + (t[10] + t[11])) + ((t[12] + t[13]) + (t[14] + t[15])))


@njit(nogil=True, cache=True, fastmath=_SAME_BYTES)
def rbf_band(bins, tables, wins, r0, r1, scale, V, base, offset, dual, out, clip):
    """Add ``sum_j dual[b, j] * exp(-gamma ||h - s_j||^2)`` to ``out[b, r - r0, x]``.

    For rows ``r0 <= r < r1`` and every column, with ``h`` the concatenated
    normalised (clipped) window histograms of pixel ``(r, x)``:

    * ``h . s_j`` is kept as running box sums: ``V[w, x, j]`` (vertical sums of
      ``tables[w][bin, j]`` over the window rows, carried from row to row) and a
      horizontal running sum of ``V`` while the window slides right;
    * the exponent is ``base[r - r0, x] + offset[j] + scale * sum_w h_w . s_j``
      with ``base = -gamma ||h||^2``, ``offset = -gamma ||s_j||^2``,
      ``scale = 2 gamma``;
    * ``exp`` is :func:`_exp_f32`.  With ``clip`` the exponent is first
      clipped to ``[EXP_MIN, 0]`` (a squared distance is >= 0); without, the
      caller guarantees ``gamma ||h - s_j||^2 < -EXP_MIN`` and the loop is
      shorter;
    * the weighted sums over ``j`` are :func:`_tree_sum`: folded in a fixed
      order, and no operation is fused or regrouped (:data:`_SAME_BYTES`),
      so the result is the same to the bit on any x86-64 CPU, whatever its
      vector width or whether it has FMA.  ``k`` must be a multiple of 16.

    ``V`` must hold the vertical window sums of row ``r0`` (:func:`init_vertical`
    for each window) and holds those of row ``r1`` on return.
    """
    n_maps, H, W = bins.shape
    n_win = tables.shape[0]
    k = tables.shape[2]
    B = dual.shape[0]
    lo_clip = np.float32(EXP_MIN)
    hi_clip = np.float32(0.0)
    run = np.empty((n_win, k), np.float32)
    z = np.empty(k, np.float32)
    t = np.empty(k, np.float32)
    if k % LANES:
        raise ValueError("rbf_band: the support vectors must be padded to a multiple of 16")
    for r in range(r0, r1):
        for w in range(n_win):
            win = wins[w]
            lo = win // 2
            run[w, :] = 0.0
            for x in range(0, min(W, win - lo)):
                for j in range(k):
                    run[w, j] += V[w, x, j]
        for x in range(W):
            bv = base[r - r0, x]
            if n_win == 1:
                f = _window_scale(H, W, r, x, wins[0], scale)
                rw = run[0]
                if B == 1:  # the shipped 2-class models: exp and weight in one loop
                    db = dual[0]
                    if clip:
                        for j in range(k):
                            t[j] = db[j] * _exp_f32(min(max(_fma(f, rw[j], bv + offset[j]), lo_clip), hi_clip))
                    else:
                        for j in range(k):
                            t[j] = db[j] * _exp_f32(_fma(f, rw[j], bv + offset[j]))
                    out[0, r - r0, x] += _tree_sum(t)
                elif clip:
                    for j in range(k):
                        z[j] = _exp_f32(min(max(_fma(f, rw[j], bv + offset[j]), lo_clip), hi_clip))
                else:
                    for j in range(k):
                        z[j] = _exp_f32(_fma(f, rw[j], bv + offset[j]))
            else:
                for j in range(k):
                    z[j] = bv + offset[j]
                for w in range(n_win):
                    f = _window_scale(H, W, r, x, wins[w], scale)
                    rw = run[w]
                    for j in range(k):
                        z[j] = _fma(f, rw[j], z[j])
                for j in range(k):
                    z[j] = _exp_f32(min(max(z[j], lo_clip), hi_clip))
            if n_win > 1 or B > 1:  # the binary problems share the kernel values z
                for b in range(B):
                    db = dual[b]
                    for j in range(k):
                        t[j] = db[j] * z[j]
                    out[b, r - r0, x] += _tree_sum(t)
            # slide right: add column x - lo + win, drop column x - lo
            for w in range(n_win):
                win = wins[w]
                lo = win // 2
                xa = x - lo + win
                xd = x - lo
                rw = run[w]
                if xa < W and xd >= 0:
                    va = V[w, xa]
                    vd = V[w, xd]
                    for j in range(k):
                        rw[j] += va[j] - vd[j]
                elif xa < W:
                    va = V[w, xa]
                    for j in range(k):
                        rw[j] += va[j]
                elif xd >= 0:
                    vd = V[w, xd]
                    for j in range(k):
                        rw[j] -= vd[j]
        # slide down: add row r - lo + win, drop row r - lo
        for w in range(n_win):
            win = wins[w]
            lo = win // 2
            ra = r - lo + win
            rd = r - lo
            table = tables[w]
            for m in range(n_maps):
                for x in range(W):
                    vx = V[w, x]
                    if ra < H and rd >= 0:
                        ta = table[bins[m, ra, x]]
                        td = table[bins[m, rd, x]]
                        for j in range(k):
                            vx[j] += ta[j] - td[j]
                    elif ra < H:
                        ta = table[bins[m, ra, x]]
                        for j in range(k):
                            vx[j] += ta[j]
                    elif rd >= 0:
                        td = table[bins[m, rd, x]]
                        for j in range(k):
                            vx[j] -= td[j]


def sqnorm_work(width, n_bins, win, n_maps=1):
    """Work arrays ``(col, C)`` for :func:`window_sqnorms` on rows ``width`` pixels wide.

    float32 where every sum the kernel forms is an integer below ``2**24``
    (so exact): a slide step's terms ``diff_b (C_b + C'_b)`` have
    ``sum |diff_b| <= 2 n_maps win`` (the column that enters and the one that
    leaves, one entry per map and row) and ``C_b + C'_b <= 2 win**2``, so any
    partial sum is below ``2 n_maps win**3``; float64 for larger windows.
    """
    dtype = np.float32 if 2 * n_maps * win ** 3 < 2 ** 24 else np.float64
    return np.empty((width, n_bins), dtype), np.empty(n_bins, dtype)


# fastmath without 'arcp': sums may be reordered (they are exact), divisions stay divisions
_EXACT_FASTMATH = {"reassoc", "nsz", "nnan", "ninf", "contract"}


@njit(nogil=True, cache=True, fastmath=_EXACT_FASTMATH)
def window_sqnorms(bins, n_bins, r0, r1, win, out, col, C):
    """``out[r - r0, x] = ||h||^2`` of the normalised window histogram, exactly.

    ``col[x, b]`` counts bin ``b`` in column ``x`` over the window rows of the
    current row (updated by two scattered increments per column when the
    window moves down) and ``C`` the counts of the current window, which moves
    right by ``C += col[x_in] - col[x_out]``; the sum of squared counts then
    changes by ``sum_b diff_b (C_b + C'_b)``.  These dense loops over the bins
    vectorise; every value they form is a small integer, exact in ``col``'s
    dtype (see :func:`sqnorm_work`), so the result is exact whatever the
    order of summation.
    """
    n_maps, H, W = bins.shape
    if col.shape[0] != W or col.shape[1] != n_bins or C.shape[0] != n_bins or out.shape[0] < r1 - r0 \
            or out.shape[1] != W:
        raise ValueError("window_sqnorms: work or output arrays do not match the bins")
    lo = win // 2
    zero = col.dtype.type(0.0)
    col[:, :] = zero
    ra = max(0, r0 - lo)
    rb = min(H, r0 - lo + win)
    for m in range(n_maps):
        for rr in range(ra, rb):
            for x in range(W):
                col[x, bins[m, rr, x]] += 1
    for r in range(r0, r1):
        nr = min(H, r - lo + win) - max(0, r - lo)
        C[:] = zero
        for x in range(0, min(W, win - lo)):
            cx = col[x]
            for b in range(n_bins):
                C[b] += cx[b]
        ss = 0.0
        for b in range(n_bins):
            ss += np.float64(C[b]) * np.float64(C[b])
        for x in range(W):
            nc = min(W, x - lo + win) - max(0, x - lo)
            n = nr * nc
            out[r - r0, x] = ss / (n * n)
            xa = x - lo + win
            xd = x - lo
            acc = zero
            if xa < W and xd >= 0:
                a = col[xa]
                d = col[xd]
                for b in range(n_bins):
                    diff = a[b] - d[b]
                    c = C[b]
                    cn = c + diff
                    acc += diff * (c + cn)
                    C[b] = cn
            elif xa < W:
                a = col[xa]
                for b in range(n_bins):
                    diff = a[b]
                    c = C[b]
                    cn = c + diff
                    acc += diff * (c + cn)
                    C[b] = cn
            elif xd >= 0:
                d = col[xd]
                for b in range(n_bins):
                    diff = -d[b]
                    c = C[b]
                    cn = c + diff
                    acc += diff * (c + cn)
                    C[b] = cn
            ss += acc
        # move the column counts down to the window rows of row r + 1
        rA = r - lo + win
        rD = r - lo
        for m in range(n_maps):
            if rA < H:
                for x in range(W):
                    col[x, bins[m, rA, x]] += 1
            if rD >= 0:
                for x in range(W):
                    col[x, bins[m, rD, x]] -= 1


def lbp_code_lut(uniform):
    """(256,) uint8: LBP code of each 8-bit pattern ``sum_i bit_i << i``.

    ``'default'`` coding is the pattern itself; ``'nri_uniform'`` follows
    scikit-image: the 58 patterns with at most 2 transitions (read without
    wrapping) get ``1 + (n_ones - 1) * 8 + rotation`` (0 for none set, 57 for
    all set), every other pattern 58.
    """
    P = 8
    lut = np.empty(256, np.uint8)
    for pat in range(256):
        bits = [(pat >> i) & 1 for i in range(P)]
        if not uniform:
            lut[pat] = pat
            continue
        changes = sum(abs(bits[i] - bits[i + 1]) for i in range(P - 1))
        if changes > 2:
            lut[pat] = P * (P - 1) + 2
            continue
        n_ones = sum(bits)
        if n_ones == 0:
            lut[pat] = 0
        elif n_ones == P:
            lut[pat] = P * (P - 1) + 1
        else:
            first_one = bits.index(1)
            first_zero = bits.index(0)
            rot = n_ones - first_zero if first_one == 0 else P - first_one
            lut[pat] = 1 + (n_ones - 1) * P + rot
    return lut


@njit(nogil=True, cache=True, parallel=True)
def lbp_8_2(gray, rp, cp, lut, row0, col0, out):
    """LBP(8, 2) codes, bit-identical to ``skimage.feature.local_binary_pattern``.

    Follows scikit-image's arithmetic exactly (same double-precision sample
    positions ``r + rp[i]``, bilinear weights and expression order, neighbours
    outside the array read as 0), so near-ties fall the same way.  Sample
    positions depend on the row alone for rows and on the column alone for
    columns, so their floors, ceilings and weights are computed once per row
    and once per column; the image is read from a zero-padded float64 copy, so
    no pixel needs a bounds test.  ``lut`` maps the 8-bit pattern to the code
    (:func:`lbp_code_lut`).  ``gray`` may be a window of a larger image starting
    at row ``row0``, column ``col0``: sample positions use absolute rows and
    columns, so the codes of every pixel at least 2 pixels from a cut equal
    those of the whole image.  Rows run in parallel.
    """
    H, W = gray.shape
    P = 8
    pad = 3  # the samples lie within 2 pixels (radius 2): padding reads as 0
    G = np.zeros((H + 2 * pad, W + 2 * pad), np.float64)  # float64 reads: 2.5x faster than uint8 here
    for r in prange(H):
        for c in range(W):
            G[r + pad, c + pad] = gray[r, c]
    c_lo = np.empty((P, W), np.int64)
    c_hi = np.empty((P, W), np.int64)
    c_w1 = np.empty((P, W), np.float64)
    c_w0 = np.empty((P, W), np.float64)
    for i in range(P):
        for c in range(W):
            cc = (c + col0) + cp[i]
            minc = int(np.floor(cc))
            maxc = int(np.ceil(cc))
            dc = cc - minc
            c_lo[i, c] = min(max(minc - col0, -pad), W + pad - 1) + pad
            c_hi[i, c] = min(max(maxc - col0, -pad), W + pad - 1) + pad
            c_w1[i, c] = dc
            c_w0[i, c] = 1 - dc
    for r in prange(H):
        r_lo = np.empty(P, np.int64)
        r_hi = np.empty(P, np.int64)
        r_w1 = np.empty(P, np.float64)
        r_w0 = np.empty(P, np.float64)
        for i in range(P):
            rr = (r + row0) + rp[i]
            minr = int(np.floor(rr))
            maxr = int(np.ceil(rr))
            dr = rr - minr
            r_lo[i] = min(max(minr - row0, -pad), H + pad - 1) + pad
            r_hi[i] = min(max(maxr - row0, -pad), H + pad - 1) + pad
            r_w1[i] = dr
            r_w0[i] = 1 - dr
        for c in range(W):
            centre = G[r + pad, c + pad]
            pat = 0
            for i in range(P):
                a = c_lo[i, c]
                b = c_hi[i, c]
                w0 = c_w0[i, c]
                w1 = c_w1[i, c]
                top = w0 * G[r_lo[i], a] + w1 * G[r_lo[i], b]
                bottom = w0 * G[r_hi[i], a] + w1 * G[r_hi[i], b]
                tex = r_w0[i] * top + r_w1[i] * bottom
                if tex - centre >= 0:
                    pat |= 1 << i
            out[r, c] = lut[pat]


@njit(nogil=True, cache=True, fastmath=_SAME_BYTES)
def logistic(decision, a, b, out):
    """``out = 1 / (1 + exp(a * decision + b))`` in float32 (Platt's sigmoid), the same bits on any CPU.

    ``a * decision + b`` is one :func:`_fma`, clipped to ``[EXP_MIN, 88]``
    (beyond, the probability is 0 or 1 to float32 precision), and ``exp`` is
    :func:`_exp_f32`; numpy's ``tanh`` and ``exp`` take other code paths on
    CPUs with other vector units, and differ in the last bit.
    """
    d = decision.ravel()
    o = out.ravel()
    lo = np.float32(EXP_MIN)
    hi = np.float32(88.0)
    a32 = np.float32(a)
    b32 = np.float32(b)
    one = np.float32(1.0)
    for i in range(d.shape[0]):
        o[i] = one / (one + _exp_f32(min(max(_fma(a32, d[i], b32), lo), hi)))


def gaussian_weights(sigma: float) -> np.ndarray:
    """Half of OpenCV's float32 Gaussian kernel for ``sigma``: ``w[0]`` the centre, ``w[k]`` at +-k.

    The size is OpenCV's for float images, ``round(8 sigma + 1) | 1``; the
    weights are computed in float64, normalised and rounded to float32.
    """
    ksize = int(np.floor(sigma * 8 + 1 + 0.5)) | 1
    r = ksize // 2
    x = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-(x * x) / (2.0 * sigma * sigma))
    g /= g.sum()
    return np.ascontiguousarray(g[r:].astype(np.float32))


@njit(inline="always")
def _reflect(i, n):
    """OpenCV's BORDER_REFLECT index (``fedcba|abcdefgh|hgfedcb``), any distance outside ``0..n-1``."""
    if n == 1:
        return 0
    while i < 0 or i >= n:
        i = -i - 1 if i < 0 else 2 * n - i - 1
    return i


@njit(nogil=True, cache=True, parallel=True, fastmath=_SAME_BYTES)
def gaussian_blur(src, w, out):
    """Separable Gaussian filter of a float32 image, reflecting at the edges, the same bits on any CPU.

    ``w`` is the half kernel (:func:`gaussian_weights`).  Each pass forms
    ``w[0] x_i + sum_k w[k] (x_{i-k} + x_{i+k})`` with the taps in order, by
    :func:`_fma`, one output row (columns in parallel lanes) at a time: no sum
    is regrouped, so the result does not depend on the vector width, unlike
    ``cv2.GaussianBlur`` (whose AVX2 and SSE paths differ in the last bits).
    ``out`` may be ``src``.
    """
    H, W = src.shape
    r = w.shape[0] - 1
    tmp = np.empty((H, W), np.float32)
    for i in prange(H):  # along rows
        row = np.empty(W + 2 * r, np.float32)
        for x in range(W + 2 * r):
            row[x] = src[i, _reflect(x - r, W)]
        acc = tmp[i]
        for x in range(W):
            acc[x] = w[0] * row[x + r]
        for k in range(1, r + 1):
            wk = w[k]
            for x in range(W):
                acc[x] = _fma(wk, row[x + r - k] + row[x + r + k], acc[x])
    for i in prange(H):  # along columns
        acc = np.empty(W, np.float32)
        c = tmp[i]
        for x in range(W):
            acc[x] = w[0] * c[x]
        for k in range(1, r + 1):
            wk = w[k]
            up = tmp[_reflect(i - k, H)]
            down = tmp[_reflect(i + k, H)]
            for x in range(W):
                acc[x] = _fma(wk, up[x] + down[x], acc[x])
        out[i, :] = acc
