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
        # the overlay (RGB) is a preview at every 2nd pixel: its world file gives 2 x the pixel size
        step = 2 if kind == "overlay" else 1
        with rasterio.open(path) as ds:  # ...the pictures are where the orthophoto is
            assert ds.crs.to_string() == "EPSG:25830", kind
            assert tuple(ds.transform)[:6] == pytest.approx([t[0] * step, t[1], t[2], t[3], t[4] * step, t[5]]), kind
            assert ds.shape == (800 // step, 800 // step), kind
            assert ds.bounds == pytest.approx((t[2], t[5] - 200.0, t[2] + 200.0, t[5])), kind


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
        elif kind == "classes_tif":  # what the map says: free, occupied vineyard, other obstacles; unknown 255
            assert set(np.unique(data)) <= {0, 1, 2, 255}
            with rasterio.open(files[kind]) as ds:
                names = {int(k[6:]): v for k, v in ds.tags().items() if k.startswith("class_")}
                assert names == {0: "free", 1: "vineyard", 2: "obstacle"}
                np.testing.assert_array_equal(data == 0, m.grid == 0)
                np.testing.assert_array_equal(np.isin(data, (1, 2)), m.grid == 100)
                np.testing.assert_array_equal(data == 255, m.grid == -1)
                for i, name in names.items():
                    assert ds.colormap(1)[i][:3] == CLASS_COLOURS[name]
        else:
            assert data.max() <= 100
    with rasterio.open(files["obstacles_tif"]) as ds:
        pobs = ds.read(1)
    # the default map is occupied where the obstacle probability reaches the stage's threshold (percent, rounded;
    # specks and holes under --min-area are the exceptions)
    from vinemap.traversability import load_traversability

    t = round(100 * load_traversability().threshold)
    occupied = m.grid == 100
    assert (pobs[occupied] >= t - 1).mean() > 0.99 and (pobs[m.grid == 0] <= t + 1).mean() > 0.99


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
        assert f["properties"]["area_m2"] == pytest.approx(one.sum() * 0.0625, abs=0.0051)  # written to 0.01 m²
        assert f["properties"]["mean_probability"] == pytest.approx(prob[one].mean() / 100, abs=1e-3)


def test_with_rows_the_parcels_file_also_holds_the_rows_and_corridors(tmp_path):
    """--gis --rows: the parcels GeoJSON holds the class map's parcels (layer "parcels") and every feature of
    the rows GeoJSON (layer "rows"): parcels, row centrelines and corridor mid-lines, in one file."""
    pyogrio = pytest.importorskip("pyogrio", reason="pyogrio (GDAL) is in the test extra")
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--gis", "--rows"])
    assert r.exit_code == 0, r.output
    files = map_files(tmp_path / "sample_tile.yaml")
    both = json.loads(files["parcels_geojson"].read_text())
    rows = json.loads(files["rows_geojson"].read_text())
    layers = [f["properties"]["layer"] for f in both["features"]]
    assert layers.count("parcels") > 0 and layers.count("rows") == len(rows["features"])
    kinds = {f["properties"]["kind"] for f in both["features"] if f["properties"]["layer"] == "rows"}
    assert {"parcel", "row", "corridor"} <= kinds
    back = [dict(f, properties={k: v for k, v in f["properties"].items() if k != "layer"})
            for f in both["features"] if f["properties"]["layer"] == "rows"]
    assert back == rows["features"]
    assert pyogrio.read_info(files["parcels_geojson"])["features"] == len(both["features"])


def test_a_map_over_the_sheet_size_is_written_as_sheets_with_an_index(tmp_path):
    """--sheet-size 300 on the 800 x 800 sample: 3 x 3 map_server sheets whose cells, placed by their own
    origins, are the single map's; an index (YAML + footprints GeoJSON) that info reads; GDAL places each
    sheet's PGM in the CRS."""
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "one"), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    whole = read_map(tmp_path / "one" / "sample_tile.yaml")
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "s"), "--vineyard-only",
                                  "--sheet-size", "300"])
    assert r.exit_code == 0, r.output
    index = yaml.safe_load((tmp_path / "s" / "sample_tile_sheets.yaml").read_text())
    assert index["width"] == index["height"] == 800 and len(index["sheets"]) == 9
    stitched = np.full((800, 800), 7, np.int8)
    ox, oy, _ = whole.metadata.origin
    for e in index["sheets"]:
        m = read_map(tmp_path / "s" / e["yaml"])
        assert max(m.shape) <= 300 and (m.width, m.height) == (e["width"], e["height"])
        sx, sy, _ = m.metadata.origin
        c0, r0 = round((sx - ox) / 0.25), 800 - round((sy - oy) / 0.25) - m.height
        stitched[r0:r0 + m.height, c0:c0 + m.width] = m.grid
        with rasterio.open(map_files(tmp_path / "s" / e["yaml"])["image"]) as ds:
            assert ds.crs.to_string() == "EPSG:25830"
            assert ds.bounds.left == pytest.approx(419745.5 + 0.25 * c0)
            assert ds.bounds.top == pytest.approx(4624015.75 - 0.25 * r0)
    np.testing.assert_array_equal(stitched, whole.grid)
    fc = json.loads((tmp_path / "s" / index["files"]["footprints"]).read_text())
    assert len(fc["features"]) == 9 and fc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::25830"
    r = CliRunner().invoke(main, ["info", str(tmp_path / "s" / "sample_tile_sheets.yaml")])
    assert r.exit_code == 0 and "9 sheets of at most 300 cells a side" in r.output
    (tmp_path / "s" / "sample_tile_r2c2.yaml").unlink()
    r = CliRunner().invoke(main, ["info", str(tmp_path / "s" / "sample_tile_sheets.yaml")])
    assert r.exit_code == 1 and "1 sheet(s) missing: sample_tile_r2c2.yaml" in r.output


def _sheet_map_names(index_path):
    """The names a sheet map's folder should hold: the index, the files it names (with their sidecars), and
    each sheet's YAML, files and sidecars."""
    from conftest import map_folder_names

    doc = yaml.safe_load(index_path.read_text())
    names = {index_path.name}
    for n in doc["files"].values():
        names.add(n)
        if n.endswith(".png"):
            stem = n[: -len(".png")]
            names |= {stem + ".pgw", stem + ".prj", n + ".aux.xml"}
    for e in doc["sheets"]:
        names |= set(map_folder_names(index_path.parent / e["yaml"]))
    return sorted(names)


def test_rebuilds_as_sheets_or_whole_leave_only_the_current_map(tmp_path):
    """Issue 23: a rebuild with another sheet layout left the old layout's sheets (each naming the index), a
    single map rebuilt as sheets kept its YAML beside the index, and the index's superseded pictures were
    never removed. Each --overwrite now leaves exactly the current map."""
    from conftest import map_folder_names

    out = tmp_path / "o"
    base = ["build", str(SAMPLE), "-o", str(out), "--vineyard-only", "--overwrite"]
    r = CliRunner().invoke(main, base)
    assert r.exit_code == 0, r.output
    index = out / "sample_tile_sheets.yaml"
    for size, n in (("300", 9), ("400", 4)):
        r = CliRunner().invoke(main, [*base, "--sheet-size", size])
        assert r.exit_code == 0, r.output
        assert len(yaml.safe_load(index.read_text())["sheets"]) == n
        assert sorted(p.name for p in out.iterdir()) == _sheet_map_names(index)
    r = CliRunner().invoke(main, base)  # and whole again: the index and its sheets go
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in out.iterdir()) == map_folder_names(out / "sample_tile.yaml")


def test_a_sheet_build_holds_the_folder_lock_from_its_first_sheet_to_its_index(tmp_path, monkeypatch):
    """Issue 23: two sheet builds of one name at once both exited 0 with an index naming sheets of the other
    build: the lock was taken per sheet. It is now held for the whole build, so another writer waits."""
    import subprocess
    import sys

    from vinemap.io import atomic

    out = tmp_path / "o"
    probe = ("import sys\nfrom pathlib import Path\nfrom vinemap.io.atomic import folder_lock\n"
             "try:\n    with folder_lock(Path(sys.argv[1]), timeout=0.3):\n        print('got it')\n"
             "except Exception as exc:\n    print('busy')\n")
    seen = []
    real = atomic.write_map_set

    def write_then_probe(folder, name, *a, **k):
        paths = real(folder, name, *a, **k)
        if not name.endswith("_sheets"):  # between two sheets, and between the last sheet and the index
            r = subprocess.run([sys.executable, "-c", probe, str(out)], capture_output=True, text=True)
            seen.append(r.stdout.strip() or r.stderr)
        return paths

    monkeypatch.setattr(atomic, "write_map_set", write_then_probe)
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(out), "--vineyard-only", "--sheet-size", "400"])
    assert r.exit_code == 0, r.output
    assert seen == ["busy"] * 4
