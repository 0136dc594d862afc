"""A 4th GeoTIFF band is alpha only where GDAL says so; 16-bit PNGs are refused, not reduced (#13)."""

from __future__ import annotations

import numpy as np
import pytest

from vinemap.errors import ImageReadError
from vinemap.io.image import read_tile


def _geotiff(path, bands, alpha: bool):
    import rasterio
    from rasterio.enums import ColorInterp
    from rasterio.transform import Affine

    with rasterio.open(path, "w", driver="GTiff", width=bands.shape[2], height=bands.shape[1], count=4,
                       dtype="uint8", crs="EPSG:25830", transform=Affine(0.25, 0, 400000, 0, -0.25, 4600000),
                       photometric="RGB", ALPHA="YES" if alpha else "NO") as ds:
        ds.write(bands)
        if not alpha:
            ds.colorinterp = [ColorInterp.red, ColorInterp.green, ColorInterp.blue, ColorInterp.undefined]


@pytest.fixture()
def four_bands():
    rng = np.random.default_rng(0)
    b = rng.integers(0, 256, (4, 60, 80), dtype=np.uint8)
    b[3] = 0
    b[3, :, :20] = 200  # a 4th band mostly 0: as alpha, 75 % of the tile would be no-data
    return b


def test_nir_fourth_band_is_not_alpha(tmp_path, four_bands):
    import rasterio

    p = tmp_path / "nir.tif"
    _geotiff(p, four_bands, alpha=False)
    with rasterio.open(p) as ds:
        assert ds.colorinterp[3].name != "alpha"
    t = read_tile(p)
    assert t.valid.all()
    np.testing.assert_array_equal(t.image, np.moveaxis(four_bands[:3], 0, -1))


def test_alpha_fourth_band_masks(tmp_path, four_bands):
    import rasterio

    p = tmp_path / "rgba.tif"
    _geotiff(p, four_bands, alpha=True)
    with rasterio.open(p) as ds:
        assert ds.colorinterp[3].name == "alpha"
    t = read_tile(p)
    np.testing.assert_array_equal(t.valid, four_bands[3] > 0)
    np.testing.assert_array_equal(t.image, np.moveaxis(four_bands[:3], 0, -1))


def test_16_bit_png_is_refused(tmp_path):
    import cv2

    p = tmp_path / "deep.png"
    cv2.imwrite(str(p), np.full((40, 40, 3), 40000, np.uint16))
    assert p.read_bytes()[24] == 16
    with pytest.raises(ImageReadError, match="16-bit PNG"):
        read_tile(p)
    q = tmp_path / "ok.png"
    cv2.imwrite(str(q), np.full((40, 40, 3), 100, np.uint8))
    assert read_tile(q).image.shape == (40, 40, 3)


def test_16_bit_png_build_is_one_line_error(tmp_path):
    import cv2
    from click.testing import CliRunner

    from vinemap.cli import main

    p = tmp_path / "deep.png"
    cv2.imwrite(str(p), np.full((64, 64, 3), 40000, np.uint16))
    r = CliRunner().invoke(main, ["build", str(p), "-o", str(tmp_path / "out")])
    assert r.exit_code == 1 and "16-bit PNG" in r.output and "Traceback" not in r.output
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
