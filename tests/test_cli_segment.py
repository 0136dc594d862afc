import json
import re
import warnings

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from PIL import Image

from conftest import ROOT, SAMPLE
from vinemap.cli import main
from vinemap.io.mapfile import read_map
from vinemap.io.model import save_model


@pytest.fixture()
def model_file(tmp_path, small_model):
    return save_model(small_model, tmp_path / "model.npz")


@pytest.fixture()
def crop_tile(tmp_path, sample_image):
    """A 200x240 crop of the sample tile with a world file (0.25 m, known origin)."""
    p = tmp_path / "crop.png"
    Image.fromarray(sample_image[100:300, 150:390]).save(p)
    # centre of the upper-left pixel at (1000.125, 2049.875): corner (1000, 2050)
    p.with_suffix(".pgw").write_text("0.25\n0\n0\n-0.25\n1000.125\n2049.875\n")
    return p


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args], catch_exceptions=False)


@pytest.mark.parametrize("cmd", ["train", "segment", "evaluate", "build"])
def test_help_has_worked_example(cmd):
    r = run(cmd, "--help")
    assert r.exit_code == 0 and f"$ vinemap {cmd}" in r.output


def test_version():
    r = run("--version")
    assert r.exit_code == 0 and "0.1.0" in r.output


def test_segment_writes_pictures(tmp_path, model_file, crop_tile):
    out = tmp_path / "out"
    r = run("segment", crop_tile, "--model", model_file, "-o", out)
    assert r.exit_code == 0, r.output
    written = r.output.split()
    assert [p.rsplit("/", 1)[-1] for p in written] == ["crop_vineyard.png", "crop_classes.png", "crop_overlay.png"]
    # the heatmap and the class map are palette PNGs (one byte a pixel), pixel for pixel on the tile
    heat = Image.open(out / "crop_vineyard.png")
    assert heat.mode == "P" and np.array(heat.convert("RGB")).shape == (200, 240, 3)
    classes = Image.open(out / "crop_classes.png")
    assert classes.mode == "P"
    colours = {tuple(c) for c in np.array(classes.convert("RGB")).reshape(-1, 3)}
    assert np.array(Image.open(out / "crop_overlay.png")).shape == (200, 240, 3)
    from vinemap.render import CLASS_COLOURS

    assert colours == {CLASS_COLOURS["vineyard"], CLASS_COLOURS["other"]} == {(150, 0, 150), (215, 215, 215)}
    # refuses to clobber without --overwrite, and leaves the file alone
    before = (out / "crop_vineyard.png").read_bytes()
    r = run("segment", crop_tile, "--model", model_file, "-o", out)
    assert r.exit_code == 1 and "pass --overwrite" in r.output
    assert (out / "crop_vineyard.png").read_bytes() == before


def test_build_map_georeferenced_and_consistent(tmp_path, model_file, crop_tile):
    out = tmp_path / "maps"
    r = run("build", crop_tile, "--model", model_file, "-o", out)
    assert r.exit_code == 0, r.output
    assert r.output.split()[-1].endswith("crop.yaml")  # YAML written (and printed) last
    doc = yaml.safe_load((out / "crop.yaml").read_text())
    assert re.fullmatch(r"crop\.[0-9a-f]{8}\.pgm", doc["image"]) and doc["resolution"] == 0.25
    # the YAML names every file of the map, all beside it, all of one generation (tag)
    assert set(doc["files"]) == {"vineyard", "classes", "overlay", "occupancy"}
    from conftest import SIDECARS

    assert {p.name for p in out.iterdir() if not p.name.endswith(SIDECARS)} == \
        {"crop.yaml", doc["image"], *doc["files"].values()}
    assert {n.split("_")[0] for n in doc["files"].values()} == {doc["image"][: -len(".pgm")]}
    assert doc["origin"] == [1000.0, 2050.0 - 200 * 0.25, 0.0]
    m = read_map(out / "crop.yaml")
    assert m.shape == (200, 240)
    # occupied cells are where the model's vineyard probability is high, same orientation
    from vinemap.segment import segment_image
    from vinemap.io.model import load_model
    seg = segment_image(np.array(Image.open(crop_tile)), load_model(model_file))
    hi, lo = seg.vineyard >= 0.9, seg.vineyard <= 0.05
    assert hi.any() and lo.any()
    assert (m.grid[hi] == 100).mean() > 0.95 and (m.grid[lo] == 0).mean() > 0.95


def test_build_map_resolution(tmp_path, model_file, crop_tile):
    out = tmp_path / "maps"
    r = run("build", crop_tile, "--model", model_file, "-o", out, "--map-resolution", 0.75)
    assert r.exit_code == 0, r.output
    m = read_map(out / "crop.yaml")
    assert m.shape == (67, 80)  # ceil(200/3), 240/3
    assert m.metadata.resolution == 0.75
    # the top edge stays at y = 2050: origin moves down by the partial row
    assert m.metadata.origin[1] + 67 * 0.75 == pytest.approx(2050.0)
    r = run("build", crop_tile, "--model", model_file, "-o", out, "--map-resolution", 0.6, "--overwrite")
    assert r.exit_code == 2 and "whole multiple" in r.output


def test_build_without_georeference_uses_options(tmp_path, model_file, sample_image):
    p = tmp_path / "plain.png"
    Image.fromarray(sample_image[:100, :100]).save(p)
    r = run("build", p, "--model", model_file, "-o", tmp_path, "--resolution", 0.25, "--origin", 10, 20)
    assert r.exit_code == 0, r.output
    assert read_map(tmp_path / "plain.yaml").metadata.origin == (10.0, 20.0, 0.0)


def test_evaluate_json(tmp_path, model_file):
    r = run("evaluate", SAMPLE, SAMPLE.with_name("sample_tile_mask.png"), "--model", model_file, "--json")
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    for key in ("pixels", "accuracy", "vineyard", "classes", "confusion"):
        assert key in res
    assert set(res["vineyard"]) >= {"accuracy", "precision", "recall", "f1", "tp", "fp", "fn", "tn"}
    assert 0 <= res["accuracy"] <= 1 and res["pixels"] > 600_000
    r = run("evaluate", SAMPLE, SAMPLE.with_name("sample_tile_mask.png"), "--model", model_file)
    assert r.exit_code == 0 and "vineyard vs rest" in r.output
    r = run("evaluate", SAMPLE, SAMPLE.with_name("sample_tile_mask.png"), "--model", model_file, "--json", "-j", "1")
    assert r.exit_code == 0 and json.loads(r.output) == res


def test_segment_jobs_give_the_same_pictures(tmp_path, model_file, crop_tile):
    for jobs in ("1", "2", "5"):
        r = run("segment", crop_tile, "--model", model_file, "-o", tmp_path / jobs, "--jobs", jobs)
        assert r.exit_code == 0, r.output
    for name in ("crop_vineyard.png", "crop_classes.png", "crop_overlay.png"):
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes() \
            == (tmp_path / "5" / name).read_bytes(), name


def test_train_command(tmp_path):
    mask = SAMPLE.with_name("sample_tile_mask.png")
    out = tmp_path / "m.npz"
    r = run("train", f"{SAMPLE}:{mask}", "-o", out, "--window", 32, "--stride", 32, "--C", 10, "--gamma", 20)
    assert r.exit_code == 0, r.output
    assert out.is_file()
    r = run("train", f"{SAMPLE}", "-o", out)
    assert r.exit_code == 2 and "expected TILE:MASK" in r.output


def test_resolution_override_keeps_the_files_corner(tmp_path, model_file, crop_tile):
    """--resolution alone keeps the world file's upper-left corner; --origin alone keeps its resolution."""
    r = run("build", crop_tile, "--model", model_file, "-o", tmp_path / "a", "--resolution", 0.25)
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "a" / "crop.yaml")
    assert m.metadata.origin == (1000.0, 2050.0 - 200 * 0.25, 0.0)
    r = run("build", crop_tile, "--model", model_file, "-o", tmp_path / "b", "--origin", 5, 6)
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "b" / "crop.yaml")
    assert m.metadata.origin == (5.0, 6.0, 0.0) and m.metadata.resolution == 0.25
    assert m.metadata.extras["transform"] == [0.25, 0.0, 5.0, 0.0, -0.25, 6.0 + 200 * 0.25]


def test_output_name_keeps_dots(tmp_path, model_file, sample_image):
    p = tmp_path / "2020.06.01_tile.png"
    Image.fromarray(sample_image[:100, :100]).save(p)
    r = run("build", p, "--model", model_file, "-o", tmp_path / "o")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "2020.06.01_tile.yaml").is_file()


def test_progress_bar_shows_share_and_time_left_not_work_units(monkeypatch, capsys):
    import vinemap._cli_common as common

    monkeypatch.setattr(common, "show_progress", lambda ctx=None: True)
    with common.progress_bar("segmenting tile.png") as progress:
        progress(3_896_925, 7_793_850)
        err = capsys.readouterr().err
    assert "segmenting tile.png:  50%|" in err
    assert "row/s" not in err and "it/s" not in err and "3896925" not in err


def test_no_georeference_warned_once_and_no_raw_rasterio_warning(tmp_path):
    import rasterio

    from vinemap.cli import main as cli

    t = tmp_path / "plain.tif"
    data = np.random.default_rng(0).integers(0, 255, (3, 96, 96), dtype=np.uint8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with rasterio.open(t, "w", driver="GTiff", width=96, height=96, count=3, dtype="uint8") as ds:
            ds.write(data)
    r = CliRunner().invoke(cli, ["build", str(t), "-o", str(tmp_path / "out")])
    assert r.exit_code == 0, r.output
    assert r.output.count("has no georeference") == 1
    assert "NotGeoreferencedWarning" not in r.output and "site-packages" not in r.output


@pytest.mark.parametrize("where", ["before", "after"])
def test_verbose_before_or_after_the_subcommand(tmp_path, where):
    from conftest import SAMPLE
    from vinemap.cli import main as cli

    args = ["build", str(SAMPLE), "-o", str(tmp_path)]
    args = ["-v"] + args if where == "before" else args + ["-v"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "INFO: " in r.output and "segmented 800x800 px" in r.output


def test_local_frame_records_the_datum(tmp_path):
    """--local-frame: origin (0, 0), the corner's CRS coordinates as `datum`; overlays and GeoJSON still land
    in the right place."""
    import json

    from conftest import SAMPLE
    from vinemap.cli import main as cli

    r = CliRunner().invoke(cli, ["build", str(SAMPLE), "-o", str(tmp_path), "--local-frame"])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "sample_tile.yaml")
    assert m.metadata.origin == (0.0, 0.0, 0.0)
    assert m.metadata.extras["datum"] == {"x": 419745.5, "y": 4623815.75, "crs": "EPSG:25830"}
    plain = read_map(ROOT / "maps" / "sample_tile.yaml")
    assert (m.grid == plain.grid).all()
    # the same path in both frames: local = CRS - datum
    args = ["--robot-radius", "0.35", "-o"]
    r1 = CliRunner().invoke(cli, ["plan", str(tmp_path / "sample_tile.yaml"), "--start", "15.125", "104.875",
                                  "--goal", "190.125", "9.875"] + args + [str(tmp_path / "local.geojson"),
                                  "--overlay-image", str(tmp_path / "local.png")])
    r2 = CliRunner().invoke(cli, ["plan", str(ROOT / "maps" / "sample_tile.yaml"), "--start", "419760.625",
                                  "4623920.625", "--goal", "419935.625", "4623825.625"] + args
                            + [str(tmp_path / "utm.geojson"), "--overlay-image", str(tmp_path / "utm.png")])
    assert r1.exit_code == 0 and r2.exit_code == 0, r1.output + r2.output
    a = json.loads((tmp_path / "local.geojson").read_text())["features"][0]["geometry"]["coordinates"]
    b = json.loads((tmp_path / "utm.geojson").read_text())["features"][0]["geometry"]["coordinates"]
    assert np.allclose(a, b)
    assert (tmp_path / "local.png").read_bytes() == (tmp_path / "utm.png").read_bytes()
