"""Photometric normalisation: known gains, exact undoing of exposure and white balance, one table per raster."""

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from vinemap.errors import ModelError
from vinemap.io.image import Tile, open_spec
from vinemap.io.model import load_model, model_bytes, save_model
from vinemap.photometric import (PhotometricSource, apply_table, augment, band_log_quantiles, check_reference,
                                 lookup_table, normalise_image, normalised_source, reference_of)

ROOT = Path(__file__).resolve().parents[1]


def _image(seed=0, shape=(120, 160)):
    rng = np.random.default_rng(seed)
    return rng.integers(20, 200, shape + (3,), dtype=np.uint8)


def test_percentile_of_a_known_histogram():
    # 100 pixels: 80 at level 10, 20 at level 200 -> the 90th percentile lies half way through level 200's
    # bin, [199.5, 200.5): 199.5 + (0.9 - 0.8) / 0.2 = 200.0
    img = np.zeros((10, 10, 3), np.uint8)
    img[:8] = 10
    img[8:] = 200
    q = band_log_quantiles((img, np.ones((10, 10), bool)))
    np.testing.assert_allclose(np.exp(q), [[200.0, 200.0, 200.0]])
    # no-data pixels take no part
    valid = np.ones((10, 10), bool)
    valid[8:] = False
    np.testing.assert_allclose(np.exp(band_log_quantiles((img, valid))), [[10.4, 10.4, 10.4]])
    assert band_log_quantiles((img, np.zeros((10, 10), bool))) is None


def test_lookup_table_is_a_gain_per_band():
    measured = np.log([[100.0, 200.0, 50.0]])
    reference = np.log([[200.0, 100.0, 50.0]])
    lut = lookup_table(measured, reference)
    assert lut.dtype == np.uint8 and lut.shape == (256, 3)
    v = np.arange(256)
    np.testing.assert_array_equal(lut[:, 0], np.clip(v * 2, 0, 255))
    assert np.all(np.abs(lut[:, 1] - v * 0.5) <= 0.5 + 1e-9) and np.all(np.diff(lut[:, 1].astype(int)) >= 0)
    np.testing.assert_array_equal(lut[:, 2], v)
    # gains are bounded to 1/4..4
    np.testing.assert_array_equal(lookup_table(np.log([[1.0, 1.0, 1.0]]), reference)[:, 0], np.clip(v * 4, 0, 255))
    img = _image()
    out = apply_table(img, lut)
    np.testing.assert_array_equal(out[..., 0], lut[img[..., 0], 0])
    np.testing.assert_array_equal(out[..., 1], lut[img[..., 1], 1])
    assert apply_table(img, None) is img


@pytest.mark.parametrize("gains", [(0.85, 0.85, 0.85), (1.08, 1.0, 0.92), (1.15, 1.1, 1.05)])
def test_exposure_and_white_balance_are_undone(gains):
    """A tile and the tile with its bands scaled normalise to the same image, up to 8-bit rounding."""
    img = _image(1)
    ref = np.log([[180.0, 170.0, 150.0]])
    shifted = np.clip(np.rint(img * np.array(gains)), 0, 255).astype(np.uint8)
    a = normalise_image(img, None, ref).astype(int)
    b = normalise_image(shifted, None, ref).astype(int)
    assert np.abs(a - b).max() <= 2
    assert np.mean(a == b) > 0.5
    # and the normalised tile's own 90th percentiles are the reference's
    np.testing.assert_allclose(band_log_quantiles((normalise_image(img, None, ref), None)), ref, atol=0.01)


def test_reference_checks():
    with pytest.raises(ValueError, match="must be 1 x 3 log intensities"):
        check_reference([[1.0, 2.0]])
    with pytest.raises(ValueError, match="must be 1 x 3"):
        check_reference([[math.nan, 5.0, 5.0]])
    np.testing.assert_allclose(reference_of([np.log([[100.0, 100, 100]]), np.log([[400.0 / 4, 25, 400]])]),
                               np.log([[100.0, 50.0, 200.0]]))


def test_normalised_source_one_table_for_the_whole_raster(tmp_path, small_model):
    img = _image(2, (300, 200))
    tile = Tile(img, np.ones(img.shape[:2], bool), None, None, tmp_path / "t.png")
    assert normalised_source(tile, small_model) is tile  # a model without a reference reads rasters as they are
    model = replace(small_model, photometric=((5.0, 5.1, 4.9),))
    nt = normalised_source(tile, model)
    assert isinstance(nt, Tile)
    lut = lookup_table(band_log_quantiles(tile), np.asarray(model.photometric))
    np.testing.assert_array_equal(nt.image, apply_table(img, lut))
    # a raster read in windows: every window through the same table as the whole
    wrapped = PhotometricSource(tile, lut)
    im, va = wrapped.read_window(10, 50, 20, 90)
    np.testing.assert_array_equal(im, nt.image[10:50, 20:90])
    assert va.all() and wrapped.height == 300 and wrapped.width == 200 and wrapped.spec() is None


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")  # affine's, inside rasterio's from_origin
def test_photometric_spec_reopens_through_the_same_table(tmp_path):
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    img = _image(3, (64, 48))
    path = tmp_path / "r.tif"
    with rasterio.open(path, "w", driver="GTiff", width=48, height=64, count=3, dtype="uint8", crs="EPSG:25830",
                       transform=from_origin(400000, 4600000, 0.25, 0.25)) as ds:
        ds.write(np.moveaxis(img, -1, 0))
    from vinemap.io.image import open_raster

    raw = open_raster(path)
    lut = lookup_table(band_log_quantiles(raw), np.log([[150.0, 150.0, 150.0]]))
    src = PhotometricSource(raw, lut)
    again = open_spec(src.spec())
    np.testing.assert_array_equal(again.read_rows(0, 64)[0], apply_table(img, lut))
    np.testing.assert_array_equal(src.read_rows(0, 64)[0], again.read_rows(0, 64)[0])
    # the raster read whole and read in rows measure the same percentiles
    np.testing.assert_allclose(band_log_quantiles(raw), band_log_quantiles((img, np.ones((64, 48), bool))))


def test_model_file_keeps_the_reference(tmp_path, small_model):
    model = replace(small_model, photometric=((5.25, 5.125, 5.0),))
    p = save_model(model, tmp_path / "m.npz")
    back = load_model(p)
    assert back.photometric == ((5.25, 5.125, 5.0),)
    assert model_bytes(back) == p.read_bytes()
    assert load_model(save_model(small_model, tmp_path / "old.npz")).photometric is None


def test_model_file_with_a_bad_reference(tmp_path, small_model):
    sys.path.insert(0, str(Path(__file__).parent))
    from test_model_io import _edit_meta, _members, _write

    p = save_model(replace(small_model, photometric=((5.25, 5.125, 5.0),)), tmp_path / "m.npz")
    _write(p, _edit_meta(_members(p), resign=True, photometric=[[5.0, 5.0]]))
    with pytest.raises(ModelError, match="model metadata 'photometric' must be 1 list"):
        load_model(p)
    _write(p, _edit_meta(_members(p), resign=True, photometric=[[50.0, 5.0, 5.0]]))
    with pytest.raises(ModelError, match="inconsistent model: photometric reference"):
        load_model(p)
    _write(p, _edit_meta(_members(p), resign=True, photometric=[[10 ** 400, 5, 5]]))
    with pytest.raises(ModelError, match="must be 1 list\\(s\\) of three finite numbers"):
        load_model(p)
    with pytest.raises(ValueError, match="must be 1 x 3"):
        check_reference([[10 ** 400, 5, 5]])


def test_strided_sample_and_mosaic_sheets_measure_the_same(tmp_path):
    """A raster read in rows, and a mosaic read sheet by sheet, sample the same strided grid as the image."""
    from vinemap.io.image import MosaicRaster, Tile

    img = _image(5, (90, 130))
    valid = np.ones(img.shape[:2], bool)
    whole = (img, valid)

    class Rows:  # a raster read in rows only
        height, width = img.shape[:2]

        def read_rows(self, r0, r1):
            return img[r0:r1], valid[r0:r1]

    for n in (50, 1000, 100_000):
        np.testing.assert_array_equal(band_log_quantiles(Rows(), max_samples=n), band_log_quantiles(whole, max_samples=n))
    # a 2 x 2 mosaic of PNG sheets with world files, 45 x 65 px each (odd offsets against the stride)
    import cv2

    paths = []
    for i, (r, c) in enumerate(((0, 0), (0, 65), (45, 0), (45, 65))):
        p = tmp_path / f"s{i}.png"
        cv2.imwrite(str(p), np.ascontiguousarray(img[r:r + 45, c:c + 65, ::-1]))
        p.with_suffix(".pgw").write_text(f"0.25\n0\n0\n-0.25\n{400000 + c * 0.25 + 0.125}\n{4600000 - r * 0.25 - 0.125}\n")
        paths.append(p)
    mosaic = MosaicRaster(paths)
    assert (mosaic.height, mosaic.width) == img.shape[:2]
    for n in (50, 1000, 100_000):
        np.testing.assert_array_equal(band_log_quantiles(mosaic, max_samples=n), band_log_quantiles(whole, max_samples=n))
    # a thin strip of data that the strided grid misses is still measured (every pixel then)
    thin = np.zeros(img.shape[:2], bool)
    thin[1, 3:7] = True
    q = band_log_quantiles((img, thin), max_samples=50)
    assert q is not None
    np.testing.assert_allclose(q, band_log_quantiles((img[1:2, 3:7], None)))


def test_segment_tile_reads_the_tile_as_the_model_does(tmp_path, small_model):
    from vinemap.pipeline import segment_tile
    from vinemap.segment import segment_image

    img = np.clip(_image(6, (96, 96)).astype(int) + 40, 0, 255).astype(np.uint8)
    tile = Tile(img, np.ones(img.shape[:2], bool), None, None, tmp_path / "t.png")
    model = replace(small_model, photometric=((4.6, 4.6, 4.6),))
    seg = segment_tile(tile, model, gsd=0.25)
    ref = segment_image(normalised_source(tile, model).image, model)
    np.testing.assert_array_equal(seg.probabilities, ref.probabilities)
    raw = segment_tile(tile, model, gsd=0.25, normalise=False)
    assert not np.array_equal(raw.probabilities, seg.probabilities)


def test_augment_is_seeded_and_keeps_the_image_shape():
    img = _image(4)
    a = augment(img, np.random.default_rng(7))
    b = augment(img, np.random.default_rng(7))
    assert a.shape == img.shape and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, img)


def test_shipped_models_normalise():
    m2, m4 = load_model(), load_model(n_classes=4)
    assert m2.photometric is not None and m2.photometric == m4.photometric


@pytest.mark.slow
@pytest.mark.realdata
def test_another_light_gives_the_same_map(pnoa_dir, tmp_path):
    """scripts/shift_eval.py --shipped: each training tile under the five changes of light, against its map.

    The floors sit a little under what the README reports (the issue's target is 0.97 for every shift on
    every tile; exposure and white balance meet it, the tone curve and blur do not yet)."""
    import json
    import os
    import subprocess

    out = tmp_path / "shifts.json"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "shift_eval.py"), "--shipped", "--json", str(out)],
                       capture_output=True, text=True, env={**os.environ, "VINEMAP_DATA": str(pnoa_dir)})
    assert r.returncode == 0, r.stderr[-2000:]
    equal = json.loads(out.read_text())["cells_equal"]
    assert set(equal) == {"darker x0.85", "midtones ^0.8", "warmer R x1.08 B x0.92", "blur 0.8 px", "JPEG q60"}
    for shift, floor in FLOORS.items():
        worst = min(equal[shift].values())
        assert worst >= floor, (shift, equal[shift])


#: the worst tile's share of cells equal to the unshifted map, per shift (see the README's shift table)
FLOORS = {"darker x0.85": 0.97, "midtones ^0.8": 0.90, "warmer R x1.08 B x0.92": 0.97, "blur 0.8 px": 0.92,
          "JPEG q60": 0.95}
