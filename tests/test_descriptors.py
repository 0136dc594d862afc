import numpy as np
import pytest
from skimage.feature import local_binary_pattern

from vinemap import _dense
from vinemap.descriptors import (
    DESCRIPTORS,
    block_histogram,
    colour_ranges,
    get_descriptor,
    lbp_codes,
    pixel_bins,
    rgb_to_gray,
    window_bounds,
)


def test_descriptor_lengths():
    assert DESCRIPTORS["by-colour"].n_bins == 472 == 59 * 8
    assert DESCRIPTORS["plus-colour"].n_bins == 264 == 256 + 8
    with pytest.raises(ValueError, match="descriptor == 'hog'"):
        get_descriptor("hog")


def test_gray_known_values():
    img = np.array([[[255, 255, 255], [0, 0, 0], [255, 0, 0], [0, 255, 0], [0, 0, 255], [10, 20, 30]]], np.uint8)
    # (77 R + 150 G + 29 B + 128) >> 8
    assert rgb_to_gray(img).tolist() == [[255, 0, 77, 149, 29, (77 * 10 + 150 * 20 + 29 * 30 + 128) >> 8]]


def test_colour_ranges_octants():
    vals = [0, 127, 128, 255]
    img = np.array([[[r, g, b] for r in vals for g in vals for b in vals]], np.uint8)
    expect = [4 * (r >= 128) + 2 * (g >= 128) + (b >= 128) for r in vals for g in vals for b in vals]
    assert colour_ranges(img).ravel().tolist() == expect


def test_lbp_known_values_hand_made():
    # 6x6: a dark centre pixel surrounded by brighter values -> all 8 bits set.
    img = np.full((6, 6), 50, np.uint8)
    img[2, 2] = 10
    codes = lbp_codes(img, "default")
    assert codes[2, 2] == 255
    # interior pixels of a constant patch: every neighbour equals the centre -> 255
    flat = np.full((7, 7), 80, np.uint8)
    assert lbp_codes(flat, "default")[3, 3] == 255
    # ... which is the uniform pattern with 8 ones: nri_uniform code P*(P-1)+1 = 57
    assert lbp_codes(flat, "nri_uniform")[3, 3] == 57
    # a bright isolated pixel: no neighbour >= centre -> 0 in both codings
    img[2, 2] = 200
    assert lbp_codes(img, "default")[2, 2] == 0
    assert lbp_codes(img, "nri_uniform")[2, 2] == 0
    # border of a constant image: neighbours outside read as 0 < centre -> bits cleared
    assert lbp_codes(flat, "default")[0, 0] != 255


@pytest.mark.parametrize("method", ["default", "nri_uniform"])
@pytest.mark.parametrize("kind", ["random", "flat-ties", "tiny"])
def test_lbp_kernel_bit_identical_to_skimage(method, kind):
    rng = np.random.default_rng(1)
    if kind == "random":
        g = rng.integers(0, 256, (40, 37)).astype(np.uint8)
    elif kind == "flat-ties":  # smooth ramps give many exact/near ties at the interpolated points
        g = (np.add.outer(np.arange(64), np.arange(71)) // 3 % 7 + 100).astype(np.uint8)
    else:
        g = rng.integers(0, 3, (3, 2)).astype(np.uint8)
    ref = local_binary_pattern(g, 8, 2, method=method)
    assert np.array_equal(lbp_codes(g, method), ref.astype(np.uint8))
    assert lbp_codes(g, method).max() <= (255 if method == "default" else 58)


@pytest.mark.parametrize("method", ["default", "nri_uniform"])
def test_lbp_kernel_bit_identical_on_real_tile(sample_image, method):
    g = rgb_to_gray(sample_image)
    assert np.array_equal(lbp_codes(g, method), local_binary_pattern(g, 8, 2, method=method).astype(np.uint8))


def test_lbp_bad_method():
    with pytest.raises(ValueError, match="method == 'ror'"):
        lbp_codes(np.zeros((5, 5), np.uint8), "ror")


def test_pixel_bins_by_colour_and_plus_colour():
    img = np.zeros((7, 7, 3), np.uint8)
    img[...] = (200, 50, 50)  # octant 4
    by = pixel_bins(img, "by-colour")
    assert by.shape == (1, 7, 7)
    assert by[0, 3, 3] == 4 * 59 + 57
    plus = pixel_bins(img, "plus-colour")
    assert plus.shape == (2, 7, 7)
    assert plus[0, 3, 3] == 255 and plus[1, 3, 3] == 256 + 4


def test_block_histogram_normalised_one_hot():
    img = np.full((9, 9, 3), (200, 50, 50), np.uint8)
    bins = pixel_bins(img, "by-colour")
    h = block_histogram(bins[:, 3:6, 3:6], 472)
    expect = np.zeros(472)
    expect[4 * 59 + 57] = 1.0
    assert np.array_equal(h, expect)
    hp = block_histogram(pixel_bins(img, "plus-colour")[:, 3:6, 3:6], 264)
    assert hp.sum() == pytest.approx(2.0) and hp[255] == 1.0 and hp[260] == 1.0
    with pytest.raises(ValueError, match="empty block"):
        block_histogram(bins[:, :0, :0], 472)


def test_window_bounds_clipped():
    start, stop = window_bounds(np.arange(6), 6, 4)
    assert start.tolist() == [0, 0, 0, 1, 2, 3]
    assert stop.tolist() == [2, 3, 4, 5, 6, 6]


@pytest.mark.parametrize("descriptor", ["by-colour", "plus-colour"])
@pytest.mark.parametrize("wins", [(7,), (8,), (24,), (8, 21)])
@pytest.mark.parametrize("n_problems, clip", [(1, True), (1, False), (2, True), (2, False), (4, True), (4, False)])
def test_dense_kernels_equal_block_histograms(sample_image, descriptor, wins, n_problems, clip):
    """The box-sum kernels equal explicit histograms of the clipped windows, borders included.

    Every branch of the RBF kernel: one window or two, one binary problem or
    several, exponent clipped or not.
    """
    img = sample_image[:45, :52]
    bins = pixel_bins(img, descriptor)
    d = get_descriptor(descriptor)
    H, W = img.shape[:2]
    rng = np.random.default_rng(0)
    k, kp, gamma = 5, 16, 3.0  # the kernel takes whole lanes of 16: padded with zero-weight vectors
    sv = rng.random((k, d.n_bins * len(wins))) / d.n_bins * 4
    dual = rng.standard_normal((n_problems, k))
    tables = np.zeros((len(wins), d.n_bins, kp), np.float32)
    tables[:, :, :k] = sv.reshape(k, len(wins), d.n_bins).transpose(1, 2, 0)
    dual_p = np.zeros((n_problems, kp), np.float32)
    dual_p[:, :k] = dual
    offset = np.zeros(kp, np.float32)
    offset[:k] = -gamma * (sv * sv).sum(1)
    V = np.zeros((len(wins), W, kp), np.float32)
    for i, w in enumerate(wins):
        _dense.init_vertical(bins, tables[i], 0, w, V[i])
    sq = np.zeros((H, W))
    for w in wins:
        tmp = np.empty((H, W))
        _dense.window_sqnorms(bins, d.n_bins, 0, H, w, tmp, *_dense.sqnorm_work(W, d.n_bins, w))
        sq += tmp
    out = np.zeros((n_problems, H, W), np.float32)
    base = (-gamma * sq).astype(np.float32)
    with pytest.raises(ValueError, match="multiple of 16"):
        _dense.rbf_band(bins, tables[:, :, :k].copy(), np.array(wins, np.int64), 0, H, 2 * gamma, V[:, :, :k].copy(),
                        base, offset[:k].copy(), dual_p[:, :k].copy(), out, clip)
    _dense.rbf_band(bins, tables, np.array(wins, np.int64), 0, H, 2 * gamma, V, base, offset, dual_p, out, clip)
    pts = [(0, 0), (0, W - 1), (H - 1, 0), (H - 1, W - 1), (1, 2), (H // 2, W // 2), (3, W - 2)]
    pts += [tuple(p) for p in rng.integers(0, (H, W), (10, 2))]
    for r, c in pts:
        hs = []
        for w in wins:
            r0, r1 = window_bounds(r, H, w)
            c0, c1 = window_bounds(c, W, w)
            hs.append(block_histogram(bins[:, r0:r1, c0:c1], d.n_bins))
        h = np.concatenate(hs)
        assert sq[r, c] == pytest.approx((h * h).sum(), rel=1e-12)
        expect = dual @ np.exp(-gamma * ((h - sv) ** 2).sum(1))
        np.testing.assert_allclose(out[:, r, c], expect, rtol=2e-5, atol=2e-6)


_SQNORM_CASES = [("by-colour", 5, np.float32), ("by-colour", 48, np.float32), ("by-colour", 203, np.float32),
                 ("by-colour", 204, np.float64), ("plus-colour", 5, np.float32), ("plus-colour", 48, np.float32),
                 ("plus-colour", 161, np.float32), ("plus-colour", 162, np.float64), ("plus-colour", 203, np.float64)]


def _explicit_sqnorms(bins, n_bins, win, r, cols):
    H, W = bins.shape[1:]
    rs, re_ = window_bounds(np.array([r]), H, win)
    cs, ce = window_bounds(np.asarray(cols), W, win)
    res = []
    for c0, c1 in zip(cs, ce):
        block = bins[:, rs[0]:re_[0], c0:c1]
        n = block.shape[1] * block.shape[2]
        cnt = np.bincount(block.ravel(), minlength=n_bins).astype(np.int64)
        res.append((cnt * cnt).sum() / (n * n))
    return np.array(res)


@pytest.mark.parametrize("descriptor, win, dtype", _SQNORM_CASES)
def test_window_sqnorms_exact(sample_image, descriptor, win, dtype):
    """||h||^2 of every clipped window equals the explicit histogram's, to the last bit, for a row range."""
    d = get_descriptor(descriptor)
    img = sample_image[:230, :240] if win > 48 else sample_image[:60, :70]
    bins = pixel_bins(img, descriptor)
    H, W = img.shape[:2]
    col, counts = _dense.sqnorm_work(W, d.n_bins, win, bins.shape[0])
    assert col.dtype == dtype and counts.dtype == dtype
    r0, r1 = H // 3, H - 2
    got = np.empty((r1 - r0, W))
    _dense.window_sqnorms(bins, d.n_bins, r0, r1, win, got, col, counts)
    rng = np.random.default_rng(win)
    for r in [r0, r1 - 1] + list(rng.integers(r0, r1, 3)):
        cols = [0, W - 1] + list(rng.integers(0, W, 6))
        assert np.array_equal(got[r - r0, cols], _explicit_sqnorms(bins, d.n_bins, win, r, cols)), r


@pytest.mark.parametrize("descriptor, win, dtype", _SQNORM_CASES)
def test_window_sqnorms_exact_worst_case(sample_image, descriptor, win, dtype):
    """The largest sums: texture next to a flat no-data area, where one bin (per map) fills the
    window, so the counts and the slide steps reach their bounds.  Every column is checked."""
    d = get_descriptor(descriptor)
    H, W = win + 4, win + 40
    img = np.zeros((H, W, 3), np.uint8)
    img[:, :12] = sample_image[:H, :12]
    bins = pixel_bins(img, descriptor)
    col, counts = _dense.sqnorm_work(W, d.n_bins, win, bins.shape[0])
    r = H // 2
    got = np.empty((1, W))
    _dense.window_sqnorms(bins, d.n_bins, r, r + 1, win, got, col, counts)
    assert np.array_equal(got[0], _explicit_sqnorms(bins, d.n_bins, win, r, np.arange(W)))


def test_window_sqnorms_checks_work_arrays():
    bins = np.zeros((1, 10, 12), np.int16)
    col, counts = _dense.sqnorm_work(11, 472, 5)
    with pytest.raises(ValueError, match="do not match the bins"):
        _dense.window_sqnorms(bins, 472, 0, 10, 5, np.empty((10, 12)), col, counts)


def _one_exp(x, clip):
    """The kernel's value for one pixel and one support vector of exponent ``x`` (plus 15 of weight 0)."""
    offset = np.zeros(16, np.float32)
    offset[0] = x
    dual = np.zeros((1, 16), np.float32)
    dual[0, 0] = 1.0
    out = np.zeros((1, 1, 1), np.float32)
    _dense.rbf_band(np.zeros((1, 1, 1), np.int16), np.zeros((1, 1, 16), np.float32), np.array([3], np.int64), 0, 1,
                    0.0, np.zeros((1, 1, 16), np.float32), np.zeros((1, 1), np.float32), offset, dual, out, clip)
    return out[0, 0, 0]


@pytest.mark.parametrize("clip", [True, False])
@pytest.mark.parametrize("x", [0.0, -1e-6, -0.3, -1.0, -7.7, -40.0, -86.0])
def test_kernel_exp_accuracy(x, clip):
    """The float32 exp inside the kernel: relative error ~1e-7 over the useful range."""
    assert _one_exp(x, clip) == pytest.approx(np.exp(np.float64(np.float32(x))), rel=3e-7)


@pytest.mark.parametrize("x, expect", [(5.0, 1.0), (-200.0, np.exp(np.float32(-87.0)))])
def test_kernel_exp_clipped(x, expect):
    """With ``clip``, an exponent above 0 counts as 0 and one below -87 as -87."""
    assert _one_exp(x, True) == pytest.approx(expect, rel=3e-7)


@pytest.mark.parametrize("cut", [(0, 37), (37, 101), (101, 160), (13, 150)])
def test_lbp_strips_with_row_offset_equal_whole_image(sample_image, cut):
    """A strip computed with its absolute row offset equals the whole image's codes (2 rows from a cut)."""
    g = rgb_to_gray(sample_image[:160, :90])
    whole = lbp_codes(g)
    a, b = cut
    a0, b0 = max(0, a - 2), min(160, b + 2)
    assert np.array_equal(lbp_codes(g[a0:b0], row0=a0)[a - a0:b - a0], whole[a:b])


def test_lbp_code_lut():
    """nri_uniform: the 58 patterns with <= 2 transitions get codes 0..57 once each, the other 198 get 58."""
    uni = _dense.lbp_code_lut(True)
    counts = np.bincount(uni, minlength=59)
    assert counts[:58].tolist() == [1] * 58 and counts[58] == 198
    assert uni[0] == 0 and uni[255] == 57 and uni[0b01010101] == 58
    assert _dense.lbp_code_lut(False).tolist() == list(range(256))
