"""Streaming build: a GeoTIFF read strip by strip gives the same map as the tile in memory."""

import numpy as np
import pytest
from affine import Affine
from PIL import Image

from conftest import SAMPLE
import vinemap.pipeline as pipeline
from vinemap.io.image import GeoTiffRaster, read_tile
from vinemap.io.model import load_model
from vinemap.pipeline import MapOptions, build_map


@pytest.fixture()
def geotiff(tmp_path):
    import rasterio

    img = np.array(Image.open(SAMPLE))[:500, :420]
    p = tmp_path / "t.tif"
    with rasterio.open(p, "w", driver="GTiff", width=420, height=500, count=3, dtype="uint8", crs="EPSG:25830",
                       transform=Affine(0.25, 0, 419745.5, 0, -0.25, 4624015.75), tiled=True, blockxsize=128,
                       blockysize=128) as ds:
        ds.write(np.moveaxis(img, -1, 0))
    return p, img


def test_streamed_geotiff_equals_in_memory(geotiff):
    path, img = geotiff
    model = load_model()
    in_memory = build_map(read_tile(path), model, MapOptions())
    with GeoTiffRaster(path) as src:
        calls = []
        real = src.read_rows
        src.read_rows = lambda r0, r1: (calls.append((r0, r1)), real(r0, r1))[1]
        streamed = build_map(src, model, MapOptions(), strip_rows=128)
    assert len(calls) == 4 and max(r1 - r0 for r0, r1 in calls) < 500  # never the whole raster
    # running sums restart at strip starts (probabilities differ by ~1e-5): a cell within a hair of a
    # threshold may differ, nothing else
    assert (streamed.grid != in_memory.grid).mean() < 1e-4
    for k in ("classes", "overlay"):
        assert (streamed.pictures[k] != in_memory.pictures[k]).any(-1).mean() < 1e-4, k
    diff = np.abs(streamed.pictures["vineyard"].astype(int) - in_memory.pictures["vineyard"])
    assert diff.max() <= 2 and (diff > 0).mean() < 0.01
    assert streamed.metadata == in_memory.metadata
    assert streamed.metadata.origin == (419745.5, 4624015.75 - 500 * 0.25, 0.0)


def test_large_rasters_get_subsampled_pictures(geotiff, monkeypatch):
    path, _ = geotiff
    full = build_map(read_tile(path), load_model(), MapOptions())
    monkeypatch.setattr(pipeline, "PREVIEW_MAX", 200)  # 500 rows -> every 3rd pixel
    with GeoTiffRaster(path) as src:
        built = build_map(src, load_model(), MapOptions(), strip_rows=100)
    assert built.grid.shape == (500, 420)
    for k in ("vineyard", "classes", "overlay", "occupancy"):
        assert built.pictures[k].shape == (167, 140, 3), k
    assert np.array_equal(built.grid, full.grid)
    assert np.array_equal(built.pictures["classes"], full.pictures["classes"][::3, ::3])
