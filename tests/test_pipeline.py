"""Block-wise build: a GeoTIFF read window by window gives the map of the tile in memory."""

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

    img = np.array(Image.open(SAMPLE))[:800, :740]
    p = tmp_path / "t.tif"
    with rasterio.open(p, "w", driver="GTiff", width=740, height=800, count=3, dtype="uint8", crs="EPSG:25830",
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
        real = src.read_window
        src.read_window = lambda *w: (calls.append(w), real(*w))[1]
        streamed = build_map(src, model, MapOptions(), block_size=512)
    # first the photometric percentiles (vinemap.photometric: this small raster is sampled whole, 512 rows at
    # a time), then 2 x 2 blocks of 512 px, each read with its 128 px halo (clipped at the edges)
    assert calls == [(0, 512, 0, 740), (512, 800, 0, 740),
                     (0, 640, 0, 640), (0, 640, 384, 740), (384, 800, 0, 640), (384, 800, 384, 740)]
    # the SVM's running sums restart at window starts (probabilities in the halo move by ~1e-7): a cell
    # within a hair of a threshold may differ, nothing else
    assert (streamed.grid != in_memory.grid).mean() < 1e-4
    assert (streamed.pictures["classes"] != in_memory.pictures["classes"]).mean() < 1e-4
    assert (streamed.pictures["overlay"] != in_memory.pictures["overlay"]).any(-1).mean() < 1e-4
    diff = np.abs(streamed.pictures["vineyard"].astype(int) - in_memory.pictures["vineyard"])  # palette indices
    assert diff.max() <= 1 and (diff > 0).mean() < 0.01
    assert streamed.metadata == in_memory.metadata
    assert streamed.metadata.origin == (419745.5, 4624015.75 - 800 * 0.25, 0.0)


def test_blocks_give_the_whole_rasters_default_map(geotiff):
    """The default map built in 2 x 2 blocks is the map of the raster processed whole: the same grid and
    pictures, except (vinemap.blocks says why) the fused obstacle heatmap, where a few pixels on a rounding
    edge may move by one of its 255 palette levels (6 of 592,000 moved by one of 1024 RGB levels on this raster
    when the heatmaps were RGB)."""
    from vinemap.traversability import load_traversability

    path, _ = geotiff
    model, fusion = load_model(), load_traversability()
    whole = build_map(read_tile(path), model, MapOptions(), traversability=fusion)
    with GeoTiffRaster(path) as src:
        blocks = build_map(src, model, MapOptions(), traversability=fusion, block_size=512)
    assert np.array_equal(blocks.grid, whole.grid)
    assert 0.05 < np.mean(whole.grid == 100) < 0.95
    for k in whole.pictures:
        if k == "obstacles":
            diff = np.abs(blocks.pictures[k].astype(int) - whole.pictures[k])  # palette indices
            assert diff.max() <= 1 and (diff > 0).mean() < 1e-4
        else:
            assert np.array_equal(blocks.pictures[k], whole.pictures[k]), k


def test_large_rasters_get_subsampled_pictures(geotiff, monkeypatch):
    path, _ = geotiff
    full = build_map(read_tile(path), load_model(), MapOptions())
    monkeypatch.setattr(pipeline, "PREVIEW_MAX", 300)  # 800 rows -> every 3rd pixel
    with GeoTiffRaster(path) as src:  # in blocks of 512 px: the pictures' pixels fall at 513, 516, ... there
        built = build_map(src, load_model(), MapOptions(), block_size=512)
    assert built.grid.shape == (800, 740)
    for k in ("vineyard", "classes", "occupancy"):  # palette indices (the occupancy picture: grey)
        assert built.pictures[k].shape == (267, 247), k
    assert built.pictures["overlay"].shape == (134, 124, 3)  # RGB, every OVERLAY_STEP = 2nd picture pixel
    assert built.steps == {"vineyard": 3, "classes": 3, "overlay": 6, "occupancy": 3}
    assert np.array_equal(built.grid, full.grid)
    assert np.array_equal(built.pictures["classes"], full.pictures["classes"][::3, ::3])
    assert np.array_equal(built.pictures["overlay"], full.pictures["overlay"][::3, ::3])
