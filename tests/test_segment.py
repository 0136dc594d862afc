import numpy as np
import pytest

from vinemap.segment import decision_maps, decision_maps_reference, probabilities_from_decisions, segment_image


def _margin_ok(ref_prob):
    # labels must agree where the reference is not within a hair of the decision boundary
    return np.abs(ref_prob - 0.5) > 1e-3


def test_fast_path_matches_plain_reference_on_real_crop(sample_image, small_model):
    crop = sample_image[100:160, 200:270]
    ref = decision_maps_reference(crop, small_model)
    fast = decision_maps(crop, small_model)
    assert fast.shape == ref.shape == (1, 60, 70)
    p_ref = probabilities_from_decisions(ref, small_model)
    p_fast = probabilities_from_decisions(fast, small_model)
    assert np.abs(p_ref - p_fast).max() <= 1e-3
    keep = _margin_ok(p_ref[1])
    assert np.array_equal(p_ref.argmax(0)[keep], p_fast.argmax(0)[keep])
    # the crop is not trivially one class
    assert 0.05 < (p_ref[1] > 0.5).mean() < 0.95


def test_plain_reference_bands_equal_one_pass(sample_image, small_model):
    """The plain path's row bands (bounded memory) give what one pass over all pixels gives."""
    from vinemap.descriptors import dense_histograms, pixel_bins
    from sklearn.metrics.pairwise import rbf_kernel

    crop = sample_image[10:50, 20:65]
    svm = small_model.svm
    X = dense_histograms(pixel_bins(crop, "by-colour", reference=True), small_model.windows, small_model.n_bins)
    one = rbf_kernel(X.reshape(-1, X.shape[-1]), svm.support_vectors, gamma=svm.gamma) @ svm.dual_coef.T
    one = (one + svm.intercept).T.reshape(1, 40, 45)
    np.testing.assert_allclose(decision_maps_reference(crop, small_model, chunk_rows=7), one, rtol=0, atol=1e-12)


@pytest.mark.parametrize("n_jobs,band_rows", [(1, 1000), (2, 1), (3, 7), (8, 16)])
def test_threads_and_bands_do_not_change_results(sample_image, n_jobs, band_rows):
    """Work units start at fixed image rows: any thread count or band height gives the same bits."""
    from vinemap.io.model import load_model

    model = load_model(None)
    crop = sample_image[:600, :120]
    base = decision_maps(crop, model, n_jobs=1, band_rows=1000)
    other = decision_maps(crop, model, n_jobs=n_jobs, band_rows=band_rows)
    assert np.array_equal(other, base)


def test_work_units_break_at_absolute_rows(monkeypatch):
    import vinemap.segment as segment

    monkeypatch.setattr(segment, "UNIT_ROWS", 100)
    assert segment._work_units(0, 250, 0) == [(0, 100), (100, 200), (200, 250)]
    assert segment._work_units(30, 250, 40) == [(30, 60), (60, 160), (160, 250)]
    assert segment._work_units(60, 100, 40) == [(60, 100)]
    # phase: boundaries where (row + phase) % 100 == 0, e.g. a 2000-row strip cut at 2000 with a
    # smoothing halo of 17 rows starts its decisions at 1983, a boundary
    assert segment._work_units(0, 250, 0, 17) == [(0, 83), (83, 183), (183, 250)]
    assert segment._work_units(0, 300, 1983, 17) == [(0, 100), (100, 200), (200, 300)]
    assert segment._unit_floor(1983, 17) == 1983 and segment._unit_floor(1990, 17) == 1983
    assert segment._unit_floor(50, 17) == 0
    with pytest.raises(ValueError, match="n_jobs == 0"):
        segment.decision_maps(np.zeros((40, 40, 3), np.uint8), None, n_jobs=0)


def test_empty_row_range_gives_empty_map(small_model):
    bins = np.zeros((1, 40, 0), np.int16)
    assert decision_maps(None, small_model, bins=bins).shape == (1, 40, 0)
    bins = np.zeros((1, 40, 50), np.int16)
    assert decision_maps(None, small_model, bins=bins, rows=(10, 10)).shape == (1, 0, 50)


def test_segment_image_probabilities_and_nodata(sample_image, small_model):
    img = sample_image[:64, :80]
    valid = np.ones(img.shape[:2], bool)
    valid[:5, :7] = False
    seg = segment_image(img, small_model, valid=valid)
    assert seg.probabilities.shape == (2, 64, 80) and seg.probabilities.dtype == np.float32
    assert np.isnan(seg.probabilities[:, :5, :7]).all()
    ok = seg.probabilities[:, valid]
    np.testing.assert_allclose(ok.sum(0), 1.0, atol=1e-6)
    assert seg.labels[0, 0] == 255 and set(np.unique(seg.labels[valid])) <= {0, 1}


def test_image_smaller_than_window_refused(small_model):
    with pytest.raises(ValueError, match="smaller than the model's 32x32 px descriptor window"):
        segment_image(np.zeros((20, 50, 3), np.uint8), small_model)


def test_fast_path_four_classes_and_plus_colour(sample_image):
    from vinemap.descriptors import pixel_bins
    from vinemap.io.image import read_mask
    from vinemap.training import TrainingTile, train_model
    from conftest import SAMPLE

    mask = read_mask(SAMPLE.with_name("sample_tile_mask.png"), sample_image.shape[:2])
    tt = TrainingTile("s", pixel_bins(sample_image, "plus-colour"), mask)
    model, _ = train_model([tt], descriptor="plus-colour", n_classes=4, windows=(16, 24), stride=8, purity=0.6,
                           max_per_class=60, C=10.0, gamma=10.0)
    crop = sample_image[300:340, 40:90]
    ref = probabilities_from_decisions(decision_maps_reference(crop, model), model)
    fast = probabilities_from_decisions(decision_maps(crop, model), model)
    assert ref.shape == (4, 40, 50)
    assert np.abs(ref - fast).max() <= 1e-3


def test_progress_reports_all_rows(sample_image, small_model):
    calls = []
    decision_maps(sample_image[:70, :60], small_model, progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == calls[-1][1] == 70 * 60 * -(-small_model.svm.support_vectors.shape[0] // 256)
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)


@pytest.mark.parametrize("strip_rows", [64, 100, 333, 512])
@pytest.mark.parametrize("which", ["small", "shipped", "shipped-4class", "clipped"])
def test_strips_equal_whole_tile(sample_image, small_model, strip_rows, which):
    """Strip-wise processing (with halos for LBP, windows and smoothing) equals the whole tile, to the bit.

    (With the shipped model, restarting the float32 running sums anywhere else than at the
    whole tile's work-unit boundaries changes decisions by up to ~1e-3.)  The lower half of the
    image is flat, so the strips see different ||h|| ranges."""
    from dataclasses import replace

    from vinemap.io.model import load_model

    if which == "small":
        model = replace(small_model, smooth_sigma=6.0)
    elif which == "clipped":
        model = replace(small_model, svm=replace(small_model.svm, gamma=300.0), smooth_sigma=0.0)
    else:
        model = load_model(None, n_classes=4 if which == "shipped-4class" else 2)
    img = sample_image[:800, :300].copy()
    img[560:] = (90, 110, 70)
    whole = probabilities_from_decisions(decision_maps(img, model), model)
    strips = segment_image(img, model, strip_rows=strip_rows, n_jobs=2).probabilities
    assert np.array_equal(strips, whole)


def test_segment_image_progress_ends_at_total(sample_image, small_model):
    calls = []
    segment_image(sample_image[:300, :90], small_model, strip_rows=100, progress=lambda d, t: calls.append((d, t)))
    assert calls[-1][0] == calls[-1][1]
    assert all(d <= t for d, t in calls)


@pytest.mark.parametrize("tile_cols", [7, 16, 33])
def test_column_tiles_and_row_ranges_match_reference(sample_image, small_model, tile_cols, monkeypatch):
    """Narrow column tiles (halo of half a window each side) and 3 threads still give the plain result."""
    import vinemap.segment as segment

    monkeypatch.setattr(segment, "TILE_COLS", tile_cols)
    crop = sample_image[200:250, 300:371]
    ref = decision_maps_reference(crop, small_model)
    fast = decision_maps(crop, small_model, n_jobs=3, band_rows=5)
    np.testing.assert_allclose(fast, ref, atol=5e-5)


@pytest.mark.parametrize("gamma, image, clipped", [(20.0, "texture", False), (50.0, "texture", False),
                                                   (50.0, "flat", False), (60.0, "texture", True),
                                                   (600.0, "texture", True)])
def test_exponent_clipping_only_where_needed(sample_image, small_model, gamma, image, clipped, monkeypatch):
    """gamma (||h|| + ||s||)^2 with ||h|| <= 1 (one map, one window) bounds the exponent for any image:
    where it may leave the float32 exp's range (here ||s|| <= 0.27: gamma >= 54) the kernel clips,
    and still matches the plain path; otherwise it takes the shorter loop, even on a flat area where
    ||h|| = 1."""
    from dataclasses import replace

    import vinemap._dense as dense

    model = replace(small_model, svm=replace(small_model.svm, gamma=gamma))
    flags = []
    kernel = dense.rbf_band

    def spy(*args):
        flags.append(args[-1])
        return kernel(*args)

    monkeypatch.setattr(dense, "rbf_band", spy)
    crop = sample_image[100:150, 200:260] if image == "texture" else np.full((50, 60, 3), 90, np.uint8)
    fast = decision_maps(crop, model, n_jobs=1)
    assert set(flags) == {clipped}
    np.testing.assert_allclose(fast, decision_maps_reference(crop, model), atol=5e-5)


def test_logistic_is_platts_sigmoid():
    """The kernel's sigmoid equals 1 / (1 + exp(a f + b)) in float64 to float32 precision, saturating cleanly."""
    from vinemap import _dense

    d = np.array([[-1e30, -200.0, -3.5, -0.25, 0.0, 0.5, 7.0, 300.0, 1e30]], np.float32)
    out = np.empty_like(d)
    _dense.logistic(d, -1.7, 0.2, out)
    with np.errstate(over="ignore"):
        ref = 1.0 / (1.0 + np.exp(np.clip(-1.7 * d.astype(np.float64) + 0.2, -700, 700)))
    assert np.abs(out - ref).max() <= 2e-7
    assert 0 <= out[0, 0] < 1e-37 and out[0, -1] == 1.0 and np.all(np.diff(out[0]) >= 0)


@pytest.mark.parametrize("shape", [(1, 1), (3, 7), (70, 40), (300, 257)])
def test_gaussian_blur_matches_opencv(shape):
    """The portable blur is OpenCV's float GaussianBlur with BORDER_REFLECT (same kernel size), to rounding,
    also where the kernel is wider than the image (reflected again and again)."""
    import cv2

    from vinemap import _dense

    rng = np.random.default_rng(1)
    for sigma in (0.8, 3.0, 16.0):
        a = rng.normal(size=shape).astype(np.float32)
        out = np.empty_like(a)
        _dense.gaussian_blur(a, _dense.gaussian_weights(sigma), out)
        ref = cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
        assert np.abs(out - ref).max() <= 1e-6, (shape, sigma)
    w = _dense.gaussian_weights(16.0)
    assert len(w) == 65 and abs(w[0] + 2 * w[1:].sum() - 1) < 1e-6


def test_tree_sum_order_is_fixed():
    """The kernels' sums fold in one documented order (not the CPU's vector width): for values whose sum depends
    on the order, the kernel's equals that order computed in Python with float32 rounding at every step."""
    from numba import njit

    from vinemap import _dense

    rng = np.random.default_rng(2)
    t = (rng.normal(size=160) * 10.0 ** rng.integers(-6, 6, 160)).astype(np.float32)

    def python_order(v):
        v = [np.float32(x) for x in v]
        m = len(v)
        while m > 16:
            h = ((m // 16 + 1) // 2) * 16
            for i in range(m - h):
                v[i] = np.float32(v[i] + v[h + i])
            m = h
        p = [np.float32(v[2 * i] + v[2 * i + 1]) for i in range(8)]
        q = [np.float32(p[2 * i] + p[2 * i + 1]) for i in range(4)]
        s = [np.float32(q[0] + q[1]), np.float32(q[2] + q[3])]
        return np.float32(s[0] + s[1])

    got = njit(lambda x: _dense._tree_sum(x))(t.copy())
    assert got == python_order(t)
    # the order matters for these values
    assert len({python_order(t), np.float32(np.cumsum(t)[-1]), np.sum(t)}) > 1
