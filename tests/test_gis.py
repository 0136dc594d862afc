"""Outputs a GIS opens in the right place: GDAL reads them back with the map's CRS and transform."""

import json

import numpy as np
import pytest
import rasterio
import yaml
from click.testing import CliRunner

from conftest import SAMPLE
from vinemap.cli import main
from vinemap.io.mapfile import map_files, read_map
from vinemap.render import CLASS_COLOURS


@pytest.fixture(scope="module")
def gis_map(tmp_path_factory):
    out = tmp_path_factory.mktemp("gis")
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(out), "--gis", "--local-frame"])
    assert r.exit_code == 0, r.output
    return out / "sample_tile.yaml"


def test_every_picture_and_the_pgm_open_in_place(gis_map):
    """GDAL reads each PNG picture and the PGM with the raster's CRS and transform (world file + .aux.xml),
    in CRS coordinates even for a --local-frame map."""
    doc = yaml.safe_load(gis_map.read_text())
    assert doc["origin"] == [0.0, 0.0, 0.0]  # the map frame is local...
    t = doc["transform"]
    files = map_files(gis_map)
    for kind, path in files.items():
        if path.suffix not in (".png", ".pgm"):
            continue
        with rasterio.open(path) as ds:  # ...the pictures are where the orthophoto is
            assert ds.crs.to_string() == "EPSG:25830", kind
            assert tuple(ds.transform)[:6] == pytest.approx(t), kind
            assert ds.shape == (800, 800)


def test_cloud_optimized_geotiffs_read_back(gis_map):
    files = map_files(gis_map)
    m = read_map(gis_map)
    t = yaml.safe_load(gis_map.read_text())["transform"]
    for kind in ("vineyard_tif", "obstacles_tif", "classes_tif", "occupancy_tif"):
        with rasterio.open(files[kind]) as ds:
            assert ds.crs.to_string() == "EPSG:25830" and tuple(ds.transform)[:6] == pytest.approx(t), kind
            assert ds.profile["tiled"] and ds.profile["compress"] == "deflate" and ds.dtypes == ("uint8",)
            assert ds.overviews(1) and ds.nodata == 255
            data = ds.read(1)
        if kind == "occupancy_tif":  # the occupancy grid itself: 0 free, 100 occupied, 255 unknown
            np.testing.assert_array_equal(data, np.where(m.grid < 0, 255, m.grid))
        elif kind == "classes_tif":
            assert set(np.unique(data)) <= {0, 1, 255}
            with rasterio.open(files[kind]) as ds:
                names = {int(k[6:]): v for k, v in ds.tags().items() if k.startswith("class_")}
                assert sorted(names.values()) == ["other", "vineyard"]
                for i, name in names.items():
                    assert ds.colormap(1)[i][:3] == CLASS_COLOURS[name]
        else:
            assert data.max() <= 100
    with rasterio.open(files["obstacles_tif"]) as ds:
        pobs = ds.read(1)
    # the default map is occupied where the obstacle probability reaches the stage's 0.6 (percent, rounded)
    occupied = m.grid == 100
    assert (pobs[occupied] >= 59).mean() > 0.99 and (pobs[m.grid == 0] <= 61).mean() > 0.99


def test_parcels_are_the_class_maps_vineyard_regions(gis_map):
    """Rasterised back, the parcel polygons are the class map's vineyard regions of at least 25 m^2, pixel for
    pixel; GDAL reads them with the CRS; areas and mean probabilities agree with the rasters."""
    import cv2
    from affine import Affine
    from rasterio.features import rasterize

    pyogrio = pytest.importorskip("pyogrio", reason="pyogrio (GDAL) is in the test extra")
    files = map_files(gis_map)
    path = files["parcels_geojson"]
    assert pyogrio.read_info(path)["crs"] == "EPSG:25830"
    fc = json.loads(path.read_text())
    with rasterio.open(files["classes_tif"]) as ds:
        classes, t = ds.read(1), ds.transform
        k = next(int(key[6:]) for key, v in ds.tags().items() if key.startswith("class_") and v == "vineyard")
    with rasterio.open(files["vineyard_tif"]) as ds:
        prob = ds.read(1)
    vine = (classes == k).astype(np.uint8)
    n, comp, stats, _ = cv2.connectedComponentsWithStats(vine, connectivity=8)
    big = np.isin(comp, np.flatnonzero(stats[:, cv2.CC_STAT_AREA] >= 400)[1:] if n > 1 else [])
    feats = [f for f in fc["features"] if f["properties"]["class"] == "vineyard"]
    assert feats and len(feats) == int((stats[1:, cv2.CC_STAT_AREA] >= 400).sum())
    back = rasterize([(f["geometry"], 1) for f in feats], out_shape=classes.shape, transform=Affine(*t[:6]),
                     dtype=np.uint8)
    np.testing.assert_array_equal(back.astype(bool), big)
    for f in feats:
        one = rasterize([(f["geometry"], 1)], out_shape=classes.shape, transform=Affine(*t[:6]),
                        dtype=np.uint8).astype(bool)
        assert f["properties"]["area_m2"] == pytest.approx(one.sum() * 0.0625)
        assert f["properties"]["mean_probability"] == pytest.approx(prob[one].mean() / 100, abs=1e-3)
