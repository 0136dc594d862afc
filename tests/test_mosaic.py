"""Several sheets as one raster, and CRS safety (issue: whole estates and regions)."""

import os
import subprocess
import sys

import numpy as np
import pytest
import yaml
from PIL import Image
from click.testing import CliRunner

from conftest import SAMPLE
from vinemap.cli import main
from vinemap.io.mapfile import map_files, read_map

ORIGIN = (419745.5, 4624015.75)  # the sample's upper-left corner, EPSG:25830, 0.25 m/px


def _tif(path, bands, x0, y0, crs="EPSG:25830", res=0.25):
    import rasterio
    from affine import Affine

    with rasterio.open(path, "w", driver="GTiff", width=bands.shape[2], height=bands.shape[1], count=bands.shape[0],
                       dtype="uint8", crs=crs, transform=Affine(res, 0, x0, 0, -res, y0)) as ds:
        ds.write(bands)
    return path


def _sample_bands():
    from PIL import Image

    return np.moveaxis(np.asarray(Image.open(SAMPLE).convert("RGB")), -1, 0).copy()


@pytest.fixture(scope="module")
def sheets(tmp_path_factory):
    """The real sample tile as one GeoTIFF and cut into four sheets of unequal sizes."""
    d = tmp_path_factory.mktemp("sheets")
    img = _sample_bands()
    _tif(d / "whole.tif", img, *ORIGIN)
    (d / "parts").mkdir()
    r, c = 380, 430
    for name, (r0, r1, c0, c1) in {"nw": (0, r, 0, c), "ne": (0, r, c, 800), "sw": (r, 800, 0, c),
                                   "se": (r, 800, c, 800)}.items():
        _tif(d / "parts" / f"{name}.tif", img[:, r0:r1, c0:c1], ORIGIN[0] + 0.25 * c0, ORIGIN[1] - 0.25 * r0)
    out = d / "whole_map"
    r = CliRunner().invoke(main, ["build", str(d / "whole.tif"), "-o", str(out), "--rows"])
    assert r.exit_code == 0, r.output
    return d, out / "whole.yaml"


def _same_map(a, b):
    fa, fb = map_files(a), map_files(b)
    for kind in ("image", "vineyard", "obstacles", "classes", "overlay", "occupancy", "rows", "rows_geojson"):
        assert fa[kind].read_bytes() == fb[kind].read_bytes(), kind
    da, db = (yaml.safe_load(p.read_text()) for p in (a, b))
    for key in ("resolution", "origin", "crs", "transform"):
        assert da[key] == db[key], key


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")  # affine's, inside rasterio's warp
@pytest.mark.parametrize("how", ["folder", "files", "vrt"])
def test_mosaic_gives_the_cells_of_one_raster(sheets, tmp_path, how):
    """Four GeoTIFF sheets of a real tile build exactly the map (bytes) of the tile as one GeoTIFF."""
    d, whole = sheets
    parts = sorted((d / "parts").iterdir())
    if how == "folder":
        args = [str(d / "parts")]
    elif how == "files":
        args = [str(p) for p in parts[::-1]]  # any order
    else:  # the VRT an earlier mosaic build wrote
        r = CliRunner().invoke(main, ["build", str(d / "parts"), "-o", str(tmp_path / "first"), "--vineyard-only"])
        assert r.exit_code == 0, r.output
        args = [str(map_files(tmp_path / "first" / "parts.yaml")["mosaic"])]
    r = CliRunner().invoke(main, ["build", *args, "-o", str(tmp_path), "--name", "whole", "--rows"])
    assert r.exit_code == 0, r.output
    _same_map(tmp_path / "whole.yaml", whole)
    files = map_files(tmp_path / "whole.yaml")
    if how != "vrt":
        assert yaml.safe_load((tmp_path / "whole.yaml").read_text())["source_image"] == files["mosaic"].name
        # the mosaic VRT is the map's source image: the overlay reads it
        r = CliRunner().invoke(main, ["plan", str(tmp_path / "whole.yaml"), "--pixels", "--start", "20", "780",
                                      "--goal", "780", "780", "--overlay-image", str(tmp_path / "o.png")])
        assert r.exit_code == 0, r.output


def test_mosaic_gaps_are_unknown(sheets, tmp_path):
    """Three of the four sheets: the missing quarter is no-data, so unknown in the map; far from it (beyond the
    descriptor window and the smoothing) the cells are those of the whole tile's map, but for what the
    photometric gain changes: it is measured on the raster given (here three sheets, there four)."""
    d, _ = sheets
    parts = [p for p in sorted((d / "parts").iterdir()) if p.stem != "se"]
    r = CliRunner().invoke(main, ["build", *map(str, parts), "-o", str(tmp_path), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["build", str(d / "whole.tif"), "-o", str(tmp_path / "w"), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    m, w = read_map(tmp_path / "ne_mosaic.yaml"), read_map(tmp_path / "w" / "whole.yaml")
    assert m.shape == (800, 800) and m.metadata.origin == w.metadata.origin
    assert (m.grid[380:, 430:] == -1).all()
    assert np.mean(m.grid[:250] == w.grid[:250]) > 0.98
    assert np.mean(m.grid[:, :300] == w.grid[:, :300]) > 0.98


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")  # affine's, inside rasterio's warp
def test_geographic_tile_is_reprojected_when_asked(tmp_path):
    """EPSG:4326 is refused, saying how to reproject; --reproject utm warps it to UTM 30N at ~0.25 m, and the
    map lands where the EPSG:25830 original is (same cells at the same coordinates, bar resampling)."""
    import rasterio
    from rasterio.warp import Resampling, calculate_default_transform, reproject

    from affine import Affine

    img = _sample_bands()
    src_t = Affine(0.25, 0, ORIGIN[0], 0, -0.25, ORIGIN[1])
    t, w, h = calculate_default_transform("EPSG:25830", "EPSG:4326", 800, 800, ORIGIN[0], ORIGIN[1] - 200,
                                          ORIGIN[0] + 200, ORIGIN[1])
    dst = np.zeros((3, h, w), np.uint8)
    reproject(img, dst, src_transform=src_t, src_crs="EPSG:25830", dst_transform=t, dst_crs="EPSG:4326",
              resampling=Resampling.bilinear)
    geo = tmp_path / "geo.tif"
    with rasterio.open(geo, "w", driver="GTiff", width=w, height=h, count=3, dtype="uint8", crs="EPSG:4326",
                       transform=t) as ds:
        ds.write(dst)
    r = CliRunner().invoke(main, ["build", str(geo), "-o", str(tmp_path / "no")])
    assert r.exit_code == 1
    assert r.output.strip().splitlines()[-1] == (
        f"Error: {geo}: its CRS EPSG:4326 is geographic (degrees), not metres; reproject it to a projected CRS "
        "in metres (the UTM zone of its centre, EPSG:32630): gdalwarp -t_srs EPSG:32630 -r bilinear IN.tif "
        "OUT.tif, or pass --reproject EPSG:32630")
    assert not (tmp_path / "no").exists()
    r = CliRunner().invoke(main, ["build", str(geo), "-o", str(tmp_path), "--reproject", "utm", "--vineyard-only"])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "geo.yaml")
    assert m.metadata.extras["crs"] == "EPSG:32630"
    assert m.metadata.resolution == pytest.approx(0.25, rel=0.02)
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "ref"), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    ref = read_map(tmp_path / "ref" / "sample_tile.yaml")
    # the reference's cells at the reprojected map's cell centres (ETRS89 and WGS 84 UTM agree to < 1 m)
    rows, cols = np.mgrid[40:m.height - 40:7, 40:m.width - 40:7]
    x, y = m.xy(rows.ravel(), cols.ravel())
    rr, cc = ref.rowcol(x, y)
    inside = (rr >= 0) & (rr < 800) & (cc >= 0) & (cc < 800)
    agree = (m.grid[rows.ravel(), cols.ravel()][inside] == ref.grid[rr[inside], cc[inside]]).mean()
    assert inside.mean() > 0.95 and agree > 0.95, agree


def test_origin_without_crs_names_no_crs_and_crs_names_it(sheets, tmp_path):
    d, _ = sheets
    r = CliRunner().invoke(main, ["build", str(d / "whole.tif"), "-o", str(tmp_path / "a"), "--origin", "0", "0",
                                  "--vineyard-only"])
    assert r.exit_code == 0, r.output
    assert "--origin without --crs: the map names no CRS" in r.output
    assert "crs" not in read_map(tmp_path / "a" / "whole.yaml").metadata.extras
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "b"), "--origin", "10", "20",
                                  "--crs", "EPSG:25831", "--vineyard-only"])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "b" / "sample_tile.yaml")
    assert m.metadata.extras["crs"] == "EPSG:25831" and m.metadata.origin == (10.0, 20.0, 0.0)


def test_mosaic_of_nodata_tiles_and_overlaps_reads_like_one_raster(tmp_path):
    """Tiles with a nodata value (a pixel is no-data only where all bands are) and overlapping tiles whose
    later one is transparent where the earlier has data: the mosaic's map is the whole raster's."""
    import rasterio
    from affine import Affine

    img = _sample_bands()
    img[0, :, :] = np.where(np.arange(800)[None, :] % 7 == 0, 0, img[0])  # red 0 in places, green/blue not
    img[:, 700:, 700:] = 0  # a no-data corner
    t = Affine(0.25, 0, ORIGIN[0], 0, -0.25, ORIGIN[1])

    def write(path, bands, x0, y0, alpha=None, nodata=None):
        count = 4 if alpha is not None else 3
        with rasterio.open(path, "w", driver="GTiff", width=bands.shape[2], height=bands.shape[1], count=count,
                           dtype="uint8", crs="EPSG:25830", transform=Affine(0.25, 0, x0, 0, -0.25, y0),
                           nodata=nodata, photometric="RGB") as ds:
            ds.write(bands, [1, 2, 3])
            if alpha is not None:
                ds.write(alpha, 4)
                ds.colorinterp = [rasterio.enums.ColorInterp.red, rasterio.enums.ColorInterp.green,
                                  rasterio.enums.ColorInterp.blue, rasterio.enums.ColorInterp.alpha]

    write(tmp_path / "whole.tif", img, t.c, t.f, nodata=0)
    (tmp_path / "nd").mkdir()
    write(tmp_path / "nd" / "a.tif", img[:, :, :400], t.c, t.f, nodata=0)
    write(tmp_path / "nd" / "b.tif", img[:, :, 400:], t.c + 100, t.f, nodata=0)
    # overlap: b covers columns 300-799 but is transparent in 300-499, where a has the data
    (tmp_path / "ov").mkdir()
    write(tmp_path / "ov" / "a.tif", img[:, :, :500], t.c, t.f, nodata=0)
    alpha = np.full((800, 500), 255, np.uint8)
    alpha[:, :200] = 0
    alpha[(img[:, :, 300:] == 0).all(axis=0)] = 0
    write(tmp_path / "ov" / "b.tif", img[:, :, 300:], t.c + 75, t.f, alpha=alpha)
    builds = {}
    for name, src in (("whole", [tmp_path / "whole.tif"]), ("nd", [tmp_path / "nd"]), ("ov", [tmp_path / "ov"])):
        r = CliRunner().invoke(main, ["build", *map(str, src), "-o", str(tmp_path / f"o_{name}"), "--name", "m",
                                      "--vineyard-only"])
        assert r.exit_code == 0, r.output
        builds[name] = read_map(tmp_path / f"o_{name}" / "m.yaml").grid
    assert (builds["whole"][700:, 700:] == -1).all()
    np.testing.assert_array_equal(builds["nd"], builds["whole"])
    np.testing.assert_array_equal(builds["ov"], builds["whole"])


@pytest.mark.filterwarnings("ignore::PendingDeprecationWarning")
def test_reprojected_pixels_outside_the_source_are_no_data(tmp_path):
    """--reproject of a plain RGB tile (no alpha, no nodata): the corners outside its footprint are no-data."""
    import rasterio

    from vinemap.io.image import GeoTiffRaster

    img = _sample_bands()
    src = _tif(tmp_path / "utm.tif", img, *ORIGIN)
    with GeoTiffRaster(src, reproject="EPSG:4326") as r:
        _, valid = r.read_rows(0, r.height)
    with rasterio.open(src) as ds:
        assert ds.nodata is None and ds.count == 3
    assert 0.9 < valid.mean() < 0.999  # the rotated footprint leaves thin no-data corners
    assert not valid[0, 0] or not valid[-1, -1] or not valid[0, -1] or not valid[-1, 0]


def test_folder_of_tiles_is_not_its_own_output(sheets, tmp_path):
    import shutil

    d, _ = sheets
    shutil.copytree(d / "parts", tmp_path / "p")
    r = CliRunner().invoke(main, ["build", str(tmp_path / "p"), "-o", str(tmp_path / "p")])
    assert r.exit_code == 2
    assert "is both a folder of tiles and the output folder" in r.output
    assert sorted(q.name for q in (tmp_path / "p").iterdir()) == ["ne.tif", "nw.tif", "se.tif", "sw.tif"]


def test_coarser_occupancy_picture_is_placed_at_the_map_resolution(tmp_path):
    """With --map-resolution the occupancy picture is the coarse grid: its world file has the map's cell size."""
    import rasterio

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--map-resolution", "0.75",
                                  "--vineyard-only"])
    assert r.exit_code == 0, r.output
    files = map_files(tmp_path / "sample_tile.yaml")
    for kind in ("occupancy", "image", "vineyard"):
        with rasterio.open(files[kind]) as ds:
            left, bottom, right, top = ds.bounds
            assert (left, top) == pytest.approx(ORIGIN), kind
            assert right - left == pytest.approx(200.25 if kind != "vineyard" else 200.0), kind


def _same_files(a, b, kinds=("image", "vineyard", "obstacles", "classes", "overlay", "occupancy", "vineyard_tif",
                             "obstacles_tif", "classes_tif", "occupancy_tif", "parcels_geojson")):
    fa, fb = map_files(a), map_files(b)
    assert set(fa) - {"mosaic"} == set(fb) - {"mosaic"}
    for kind in kinds:
        if kind in fa:
            assert fa[kind].read_bytes() == fb[kind].read_bytes(), kind


@pytest.mark.parametrize("extra", [[], ["--vineyard-only"]])
def test_mosaic_in_blocks_gives_the_bytes_of_one_raster(sheets, tmp_path, extra):
    """Blocks of 512 px whose windows cross the sheets' edges (cut at rows 380, columns 430) read the
    mosaic as one raster: the same bytes as the tile as one GeoTIFF, in blocks or whole."""
    d, _ = sheets
    for out, src, bs in (("one", d / "whole.tif", "512"), ("mosaic", d / "parts", "512"),
                         ("whole", d / "whole.tif", "4096")):
        r = CliRunner().invoke(main, ["build", str(src), "-o", str(tmp_path / out), "--name", "m",
                                      "--block-size", bs, *extra])
        assert r.exit_code == 0, r.output
    _same_files(tmp_path / "one" / "m.yaml", tmp_path / "mosaic" / "m.yaml")
    if not extra:  # the default map does not read the halo's last digits (see vinemap.blocks)
        _same_files(tmp_path / "one" / "m.yaml", tmp_path / "whole" / "m.yaml")


def test_dask_workers_give_the_single_process_bytes(sheets, tmp_path):
    """--workers 2 (a local cluster of two processes, loopback only) and --scheduler (a cluster the test
    starts) build the mosaic's blocks as tasks: the bytes of the run in one process."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    from distributed import LocalCluster

    d, _ = sheets
    common = ["build", str(d / "parts"), "--name", "m", "--block-size", "512", "--gis"]
    r = CliRunner().invoke(main, [*common, "-o", str(tmp_path / "single")])
    assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, [*common, "-o", str(tmp_path / "local"), "--workers", "2"])
    assert r.exit_code == 0, r.output
    _same_files(tmp_path / "single" / "m.yaml", tmp_path / "local" / "m.yaml")
    assert (tmp_path / "single" / "m.yaml").read_bytes() == (tmp_path / "local" / "m.yaml").read_bytes()
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        r = CliRunner().invoke(main, [*common, "-o", str(tmp_path / "remote"), "--scheduler",
                                      cluster.scheduler_address])
    assert r.exit_code == 0, r.output
    _same_files(tmp_path / "single" / "m.yaml", tmp_path / "remote" / "m.yaml")


@pytest.mark.parametrize("args, code, message", [
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], 2, "not both"),
    (["--workers", "2", "--rows"], 2, "the row stage (--rows) runs in one process"),
    (["--block-size", "1000"], 2, "--block-size == 1000, must be a positive multiple of 512 px"),
    (["--scheduler", "tcp://127.0.0.1:9"], 1, "--scheduler tcp://127.0.0.1:9: cannot reach the dask scheduler"),
])
def test_block_and_cluster_options_fail_in_one_line(tmp_path, args, code, message):
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), *args])
    assert r.exit_code == code, r.output
    assert message in r.output and "Traceback" not in r.output
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("server, message", [
    ("silent", "something listens there but it is not a dask scheduler (no handshake within 0.5 s)"),
    ("http", "something listens there but it is not a dask scheduler (no handshake within 0.5 s)"),
    ("ssh", "that is an SSH server, not a dask scheduler"),
    # issue 23: a server that greets with text had its first 8 bytes read as a frame length (6.78 EiB)
    ("smtp", "something listens there but it is not a dask scheduler (it greets with b'220 mail.example')"),
])
def test_scheduler_that_does_not_speak_dask_fails_at_once(tmp_path, monkeypatch, server, message):
    """A --scheduler address where something accepts TCP but is no dask scheduler (a silent listener, an HTTP
    server) is refused in one line within the handshake timeout; dask itself waited there for minutes."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import socket
    import threading
    import time

    from vinemap import blocks

    monkeypatch.setattr(blocks, "HANDSHAKE_TIMEOUT", 0.5)
    listener = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        while True:
            try:
                conn, _ = listener.accept()
            except OSError:
                return
            held.append(conn)
            if server == "ssh":  # an SSH server greets first
                conn.sendall(b"SSH-2.0-OpenSSH_9.2\r\n")
            if server == "smtp":  # so does a mail server, with text
                conn.sendall(b"220 mail.example ESMTP ready\r\n")
            if server == "http":  # answers whatever it is sent, as an HTTP server does to a bad request
                conn.settimeout(5)
                try:
                    if conn.recv(1024):
                        conn.sendall(b"HTTP/1.0 400 Bad Request\r\n\r\n")
                except OSError:
                    pass

    threading.Thread(target=serve, daemon=True).start()
    address = "tcp://127.0.0.1:%d" % listener.getsockname()[1]
    try:
        t = time.perf_counter()
        r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "o"), "--scheduler", address])
        took = time.perf_counter() - t
    finally:
        listener.close()
        for c in held:
            c.close()
    assert r.exit_code == 1, r.output
    assert f"--scheduler {address}: " + message in r.output and "Traceback" not in r.output
    assert took < 30 and not (tmp_path / "o").exists()


def test_workers_on_a_raster_of_one_block_build_in_this_process(tmp_path, monkeypatch):
    """--workers on a raster that fits one block says so and builds it here: a local cluster would only add its
    start-up (the build took 2-3x as long); the map is the one-process map."""
    from vinemap import blocks

    def no_cluster(*a, **k):
        raise AssertionError("a local cluster was started")

    monkeypatch.setattr(blocks, "dask_client", no_cluster)
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--workers", "2"])
    assert r.exit_code == 0, r.output
    assert ("note: --workers 2: sample_tile.png (800x800 px) fits one block of --block-size 3072 px; built in "
            "this process instead (no local cluster)") in r.output
    assert (tmp_path / "sample_tile.yaml").exists()


def test_tiles_far_apart_are_refused_as_one_mosaic(tmp_path):
    """Two tiles 6 km apart would be one map of 95+ % unknown cells (26,826 x 2,622 cells, 73 s): refused in one
    line that says why and what to do; two tiles corner to corner (50 % of their box) still build."""
    img = _sample_bands()[:, :200, :200]
    (tmp_path / "far").mkdir()
    _tif(tmp_path / "far" / "a.tif", img, *ORIGIN)
    _tif(tmp_path / "far" / "b.tif", img, ORIGIN[0] + 6000.0, ORIGIN[1] - 500.0)
    r = CliRunner().invoke(main, ["build", str(tmp_path / "far"), "--name", "m", "-o", str(tmp_path / "o")])
    assert r.exit_code == 1, r.output
    assert ("mosaic of 2 tiles: they cover at most 0 % of their bounding box (24200x2200 px; corners up to "
            "6.0 km apart), so the map would be mostly unknown") in r.output
    assert "Traceback" not in r.output and not (tmp_path / "o").exists()
    (tmp_path / "diag").mkdir()
    _tif(tmp_path / "diag" / "a.tif", img, *ORIGIN)
    _tif(tmp_path / "diag" / "b.tif", img, ORIGIN[0] + 50.0, ORIGIN[1] - 50.0)
    r = CliRunner().invoke(main, ["build", str(tmp_path / "diag"), "--name", "m", "-o", str(tmp_path / "o2")])
    assert r.exit_code == 0, r.output


def test_ctrl_c_during_a_local_cluster_build_is_one_line(tmp_path):
    """Ctrl-C at the terminal reaches every process of the foreground group: the dask worker processes printed a
    KeyboardInterrupt traceback each.  They start with SIGINT ignored, so only vinemap is interrupted: it shuts
    the cluster down and says 'interrupted' (exit 130), and no map is written."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import signal

    img = np.tile(np.array(Image.open(SAMPLE).convert("RGB")), (3, 3, 1))
    Image.fromarray(img).save(tmp_path / "big.png")
    (tmp_path / "big.pgw").write_text("0.25\n0\n0\n-0.25\n419745.625\n4624015.625\n")
    p = subprocess.Popen([sys.executable, "-m", "vinemap", "-v", "build", str(tmp_path / "big.png"), "-o",
                          str(tmp_path / "o"), "--workers", "2", "--block-size", "512"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lines = []
    for line in p.stderr:  # interrupt as the first block is done: the cluster is up and busy
        lines.append(line)
        if "block 1/" in line or "block 2/" in line:
            break
    os.killpg(p.pid, signal.SIGINT)
    rest = p.communicate(timeout=120)[1]
    err = "".join(lines) + rest
    assert p.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert err.rstrip().endswith("Error: interrupted")
    assert not (tmp_path / "o" / "big.yaml").exists()


def test_blocks_log_the_share_done_and_the_time_left(tmp_path):
    """-v: every finished block logs how much of the raster is done and how long the rest should take."""
    import re

    r = CliRunner().invoke(main, ["-v", "build", str(SAMPLE), "-o", str(tmp_path), "--block-size", "512"])
    assert r.exit_code == 0, r.output
    lines = re.findall(r"INFO: block (\d)/4 done \([\d.]+ s\); (\d+)% of the raster in \d+ s, about \d+ s left",
                       r.output)
    assert sorted(int(b) for b, _ in lines) == [1, 2, 3, 4]
    assert [int(p) for _, p in lines] == sorted(int(p) for _, p in lines) and lines[-1][1] == "100"
    assert "4 blocks of 512 px (halo 256 px)" in r.output


def test_cluster_options_refuse_what_runs_in_one_process_before_starting_workers(tmp_path):
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import time

    t = time.perf_counter()
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--resolution", "0.3",
                                  "--workers", "2"])
    assert r.exit_code == 2, r.output
    assert "is resampled to the model's 0.25 m/px, which runs in one process" in r.output
    assert time.perf_counter() - t < 5  # refused before a cluster was started
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--scheduler", "ucx://127.0.0.1:1"])
    assert r.exit_code == 2 and "tcp:// or tls://" in r.output and "Traceback" not in r.output
    assert not list(tmp_path.iterdir())


def test_dask_workers_reopen_a_raster_that_was_replaced(tmp_path):
    """A worker keeps rasters open between builds; one replaced on disk (new inode/mtime) is read anew."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import os

    from distributed import LocalCluster

    img = _sample_bands()
    _tif(tmp_path / "t.tif", img, *ORIGIN)
    _tif(tmp_path / "flipped.tif", img[:, ::-1].copy(), *ORIGIN)
    common = ["--block-size", "512", "--vineyard-only", "--name", "m"]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        for out in ("first", "second"):
            if out == "second":
                os.replace(tmp_path / "flipped.tif", tmp_path / "t.tif")
            r = CliRunner().invoke(main, ["build", str(tmp_path / "t.tif"), "-o", str(tmp_path / out), *common,
                                          "--scheduler", cluster.scheduler_address])
            assert r.exit_code == 0, r.output
    r = CliRunner().invoke(main, ["build", str(tmp_path / "t.tif"), "-o", str(tmp_path / "alone"), *common])
    assert r.exit_code == 0, r.output
    _same_files(tmp_path / "second" / "m.yaml", tmp_path / "alone" / "m.yaml")
    assert map_files(tmp_path / "first" / "m.yaml")["image"].read_bytes() != \
        map_files(tmp_path / "second" / "m.yaml")["image"].read_bytes()


def test_a_mosaic_keeps_few_tiles_open(sheets, monkeypatch):
    """At most MAX_OPEN tiles are open at a time (least recently used closed first), with the same pixels."""
    from vinemap.io.image import MosaicRaster, mosaic_inputs

    d, _ = sheets
    windows = [(0, 800, 0, 800), (300, 500, 350, 520), (0, 100, 700, 800), (700, 800, 0, 50), (0, 800, 0, 800)]
    with MosaicRaster(mosaic_inputs([d / "parts"])) as m:
        want = [m.read_window(*w) for w in windows]
    monkeypatch.setattr(MosaicRaster, "MAX_OPEN", 1)
    with MosaicRaster(mosaic_inputs([d / "parts"])) as m:
        for w, (img, ok) in zip(windows, want):
            got = m.read_window(*w)
            assert len(m._open) == 1
            np.testing.assert_array_equal(got[0], img)
            np.testing.assert_array_equal(got[1], ok)


def test_a_cancelled_block_task_is_one_line_not_a_traceback(monkeypatch):
    """Issue 23: a block task the cluster dropped (a killed worker, a lost scheduler) was reported as "a dask
    task failed: FutureCancelledError: vinemap-block-0-... cancelled for reason: unknown." It now says what
    happened and what to do."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import warnings

    from distributed import Client, LocalCluster

    from vinemap.errors import VinemapError
    from vinemap.io.image import open_raster
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None)
    try:
        with Client(cluster) as client:
            real = client.submit

            def submit_then_cancel(*a, **k):
                fut = real(*a, **k)
                fut.cancel()
                return fut

            monkeypatch.setattr(client, "submit", submit_then_cancel)
            source = open_raster(SAMPLE)
            with pytest.raises(VinemapError, match=r"the dask cluster cancelled a block's task \(reason: "):
                build_map(source, load_model(None, n_classes=2), MapOptions(), block_size=512, client=client)
    finally:
        cluster.close()


def test_dask_child_loggers_are_quiet_while_vinemap_uses_the_cluster(monkeypatch):
    """Issue 23: with -q, a build whose scheduler was killed still printed dask's own 'distributed.client -
    ERROR - Failed to reconnect to scheduler after 20.00 seconds' (dask's configuration gives its child loggers
    levels of their own). Every distributed/tornado/asyncio logger is quiet inside dask_client, and restored."""
    pytest.importorskip("distributed", reason="the [dask] extra (in [test]) is not installed")
    import logging

    import distributed

    from vinemap import blocks

    class FakeCluster:
        def __init__(self, **kw):
            pass

        def close(self):
            pass

    class FakeClient:
        def __init__(self, *a, **k):
            pass

        def run(self, *a, **k):
            return {}

        def close(self):
            pass

    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    monkeypatch.setattr(distributed, "Client", FakeClient)
    child = logging.getLogger("distributed.client")
    monkeypatch.setattr(child, "level", logging.WARNING)  # as dask's logging configuration sets it
    names = [n for n in logging.root.manager.loggerDict if n.split(".")[0] in ("distributed", "tornado")]
    before = {n: logging.getLogger(n).level for n in names}
    with blocks.dask_client(workers=1):
        loud = [n for n in names if logging.getLogger(n).getEffectiveLevel() <= logging.CRITICAL]
        assert loud == []
    assert {n: logging.getLogger(n).level for n in names} == before
