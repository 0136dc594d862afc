"""Bad inputs: one table, one line per case.

Every case runs a real command and must fail with the given exit status, a
message naming the problem (and the file), no traceback, and no output files.
"""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from conftest import SAMPLE
from vinemap.cli import main

MASK = SAMPLE.with_name("sample_tile_mask.png")


# ------------------------------------------------------------------ file makers
def _png(tmp, arr, name="t.png", **kw):
    p = tmp / name
    Image.fromarray(arr, **kw).save(p)
    return p


def rgb(tmp, size=(64, 64)):
    img = np.array(Image.open(SAMPLE))[: size[0], : size[1]]
    return _png(tmp, img)


def missing(tmp):
    return tmp / "nope.png"


def empty(tmp):
    p = tmp / "empty.png"
    p.write_bytes(b"")
    return p


def truncated_png(tmp):
    p = rgb(tmp, (200, 200))
    p.write_bytes(p.read_bytes()[:3000])
    return p


def truncated_jpeg(tmp):
    p = tmp / "t.jpg"
    Image.open(SAMPLE).convert("RGB").save(p, quality=90)
    p.write_bytes(p.read_bytes()[:5000])
    return p


def _geotiff(tmp, data, name="t.tif", nodata=None, dtype="uint8"):
    import rasterio
    from affine import Affine

    p = tmp / name
    with rasterio.open(p, "w", driver="GTiff", width=data.shape[2], height=data.shape[1], count=data.shape[0],
                       dtype=dtype, crs="EPSG:25830", transform=Affine(0.25, 0.0, 1000.0, 0.0, -0.25, 2000.0),
                       nodata=nodata) as ds:
        ds.write(data.astype(dtype))
    return p


def _sample_bands(n=200):
    return np.moveaxis(np.array(Image.open(SAMPLE))[:n, :n], -1, 0)


def truncated_geotiff(tmp):
    p = _geotiff(tmp, _sample_bands())
    p.write_bytes(p.read_bytes()[:20000])
    return p


def text_as_png(tmp):
    p = tmp / "notes.png"
    p.write_text("hello, I am not an image\n")
    return p


def text_as_tif(tmp):
    p = tmp / "notes.tif"
    p.write_text("hello, I am not a GeoTIFF\n")
    return p


def grayscale(tmp):
    return _png(tmp, np.zeros((64, 64), np.uint8))


def two_channel(tmp):
    return _png(tmp, np.zeros((64, 64, 2), np.uint8), mode="LA")


def two_band_tif(tmp):
    return _geotiff(tmp, _sample_bands()[:2])


def sixteen_bit(tmp):
    p = tmp / "t16.png"
    Image.fromarray(np.zeros((64, 64), np.uint16)).save(p)
    return p


def sixteen_bit_tif(tmp):
    return _geotiff(tmp, _sample_bands().astype(np.uint16) * 256, dtype="uint16")


def too_small(tmp):
    return rgb(tmp, (30, 200))


def huge_declared(tmp):
    """A valid PNG header that declares 100000 x 100000 pixels (a decompression bomb)."""
    p = rgb(tmp, (8, 8))
    data = bytearray(p.read_bytes())
    ihdr = bytearray(data[16:29])
    ihdr[0:8] = struct.pack(">II", 100_000, 100_000)
    data[16:29] = ihdr
    data[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + bytes(ihdr)) & 0xFFFFFFFF)
    p.write_bytes(bytes(data))
    return p


def bad_model(tmp):
    p = tmp / "m.npz"
    p.write_bytes(b"PK\x03\x04 truncated")
    return p


def model_wrong_version(tmp):
    import io
    import json
    import zipfile

    from vinemap.io.model import default_model_path

    src = default_model_path(2)
    p = tmp / "m.npz"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(p, "w") as zout:
        for n in zin.namelist():
            data = zin.read(n)
            if n == "metadata.npy":
                meta = json.loads(np.load(io.BytesIO(data)).tobytes())
                meta["format_version"] = 3
                b = io.BytesIO()
                np.save(b, np.frombuffer(json.dumps(meta).encode(), np.uint8))
                data = b.getvalue()
            zout.writestr(n, data)
    return p


def mask_wrong_size(tmp):
    return _png(tmp, np.zeros((10, 10), np.uint8), name="mask.png")


def mask_bad_values(tmp):
    m = np.array(Image.open(MASK))
    m[0, 0] = 7
    return _png(tmp, m, name="mask.png")


def a_map(tmp):
    """A small valid map: 20 x 30 free cells with a wall, 0.5 m/cell."""
    grid = np.full((20, 30), 254, np.uint8)
    grid[:, 15] = 0
    Image.fromarray(grid).save(tmp / "m.pgm")
    (tmp / "m.yaml").write_text("image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
                                "occupied_thresh: 0.65\nfree_thresh: 0.196\n")
    return tmp / "m.yaml"


def map_missing_key(tmp):
    p = a_map(tmp)
    p.write_text(p.read_text().replace("resolution: 0.5\n", ""))
    return p


def map_bad_origin(tmp):
    p = a_map(tmp)
    p.write_text(p.read_text().replace("origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0]"))
    return p


def map_outside_image(tmp):
    p = a_map(tmp)
    (tmp / "sub").mkdir()
    shutil.move(tmp / "m.yaml", tmp / "sub" / "m.yaml")
    p = tmp / "sub" / "m.yaml"
    p.write_text(p.read_text().replace("image: m.pgm", "image: ../m.pgm"))
    return p


def transparent(tmp):
    img = np.array(Image.open(SAMPLE))[:100, :100]
    return _png(tmp, np.dstack([img, np.zeros((100, 100), np.uint8)]), name="clear.png")


def rotated_tif(tmp):
    import rasterio
    from affine import Affine

    p = tmp / "rot.tif"
    with rasterio.open(p, "w", driver="GTiff", width=100, height=100, count=3, dtype="uint8", crs="EPSG:25830",
                       transform=Affine(0.25, 0.05, 1000.0, 0.05, -0.25, 2000.0)) as ds:
        ds.write(_sample_bands(100))
    return p


def flipped_tif(tmp):
    import rasterio
    from affine import Affine

    p = tmp / "flip.tif"
    with rasterio.open(p, "w", driver="GTiff", width=100, height=100, count=3, dtype="uint8", crs="EPSG:25830",
                       transform=Affine(-0.25, 0.0, 1000.0, 0.0, -0.25, 2000.0)) as ds:
        ds.write(_sample_bands(100))
    return p


def void_mask(tmp):
    return _png(tmp, np.full((800, 800), 255, np.uint8), name="mask.png")


def one_class_mask(tmp):
    return _png(tmp, np.zeros((800, 800), np.uint8), name="mask.png")


def a_file(tmp):
    p = tmp / "file"
    p.write_text("x")
    return p


def _tif_at(tmp, name, x0, y0, crs="EPSG:25830", res=0.25, n=100):
    import rasterio
    from affine import Affine

    p = tmp / name
    with rasterio.open(p, "w", driver="GTiff", width=n, height=n, count=3, dtype="uint8", crs=crs,
                       transform=Affine(res, 0.0, x0, 0.0, -res, y0)) as ds:
        ds.write(_sample_bands(n))
    return p


def sheets_two_crs(tmp):
    (tmp / "s").mkdir(exist_ok=True)
    _tif_at(tmp / "s", "a.tif", 1000.0, 2000.0)
    _tif_at(tmp / "s", "b.tif", 1025.0, 2000.0, crs="EPSG:25831")
    return tmp / "s"


def sheets_two_sizes(tmp):
    (tmp / "s").mkdir(exist_ok=True)
    _tif_at(tmp / "s", "a.tif", 1000.0, 2000.0)
    _tif_at(tmp / "s", "b.tif", 1025.0, 2000.0, res=0.5)
    return tmp / "s"


def sheets_off_grid(tmp):
    (tmp / "s").mkdir(exist_ok=True)
    _tif_at(tmp / "s", "a.tif", 1000.0, 2000.0)
    _tif_at(tmp / "s", "b.tif", 1025.1, 2000.0)
    return tmp / "s"


def sheet_a(tmp):
    return _tif_at(tmp, "a.tif", 1000.0, 2000.0)


def bare_png(tmp):
    return _png(tmp, np.array(Image.open(SAMPLE))[:100, :100], name="bare.png")


def empty_folder(tmp):
    (tmp / "none").mkdir()
    (tmp / "none" / "notes.txt").write_text("x")
    return tmp / "none"


def geographic_tif(tmp):
    return _tif_at(tmp, "geo.tif", -4.0, 41.8, crs="EPSG:4326", res=3e-6)


def mercator_tif(tmp):
    return _tif_at(tmp, "merc.tif", -445000.0, 5136000.0, crs="EPSG:3857")


def feet_tif(tmp):
    return _tif_at(tmp, "feet.tif", 6000000.0, 2000000.0, crs="EPSG:2227", res=1.0)


def fifo_rows(tmp):
    import os

    p = tmp / "rows.geojson"
    os.mkfifo(p)
    return p


def zero_pixel_world_file(tmp):
    """A PNG whose world file gives a pixel size of 0 (was reported as a "tile of 1x1 px")."""
    p = rgb(tmp, (64, 64))
    p.with_suffix(".pgw").write_text("0\n0\n0\n-0\n419595.5\n4623566.5\n")
    return p


def zero_pixel_tif(tmp):
    import rasterio
    from affine import Affine

    p = tmp / "zero.tif"
    with rasterio.open(p, "w", driver="GTiff", width=64, height=64, count=3, dtype="uint8", crs="EPSG:25830",
                       transform=Affine(0.0, 0.0, 1000.0, 0.0, 0.0, 2000.0)) as ds:
        ds.write(_sample_bands(64))
    return p


def one_px(tmp):
    return rgb(tmp, (1, 1))


def two_px(tmp):
    return rgb(tmp, (2, 2))


def _corridor_rows(tmp, x0_text, name="rows.geojson"):
    p = tmp / name
    p.write_text('{"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"kind": '
                 '"corridor"}, "geometry": {"type": "LineString", "coordinates": [[' + x0_text + ', 2], [3, 4]]}}]}')
    return p


def rows_400_digits(tmp):
    return _corridor_rows(tmp, "1" * 400)


def rows_5000_digits(tmp):
    return _corridor_rows(tmp, "1" * 5000)


def rows_too_many_corridors(tmp):
    import json

    feat = {"type": "Feature", "properties": {"kind": "corridor"},
            "geometry": {"type": "LineString", "coordinates": [[1, 2], [3, 4]]}}
    p = tmp / "rows.geojson"
    p.write_text('{"type": "FeatureCollection", "features": [' + ",".join([json.dumps(feat)] * 100_001) + "]}")
    return p


def vrt_missing_source(tmp):
    """A VRT whose one source is gone (GDAL opens it; reading its pixels fails)."""
    from vinemap.io.image import mosaic_vrt

    src = _tif_at(tmp, "gone.tif", 1000.0, 2000.0)
    p = tmp / "m.vrt"
    p.write_text(mosaic_vrt([src.resolve()]))
    src.unlink()
    return p


OUT = "{out}"

# case id, files to make (name -> maker), argv (with {name} placeholders), exit status, message
CASES = [
    ("missing", {"t": missing}, ["segment", "{t}", "-o", OUT], 1, "nope.png: no such file"),
    ("empty", {"t": empty}, ["segment", "{t}", "-o", OUT], 1, "empty.png: empty file"),
    ("truncated-png", {"t": truncated_png}, ["segment", "{t}", "-o", OUT], 1, "t.png: corrupt or truncated image"),
    ("truncated-jpeg", {"t": truncated_jpeg}, ["segment", "{t}", "-o", OUT], 1, "t.jpg: corrupt or truncated image"),
    ("truncated-geotiff", {"t": truncated_geotiff}, ["build", "{t}", "-o", OUT], 1, "t.tif: corrupt or truncated"),
    ("text-as-png", {"t": text_as_png}, ["segment", "{t}", "-o", OUT], 1, "notes.png: not a readable image"),
    ("text-as-tif", {"t": text_as_tif}, ["build", "{t}", "-o", OUT], 1, "notes.tif: not a TIFF file"),
    ("min-area-over-the-tile", {"t": rgb}, ["build", "{t}", "-o", OUT, "--min-area", "1e308"], 2,
     "--min-area == 1e+308 m², larger than the whole tile"),
    ("map-yaml-as-tile", {"y": a_map}, ["build", "{y}", "-o", OUT], 1,
     "m.yaml: not a readable image: this is a map YAML file; pass the tile"),
    ("tile-as-map-yaml", {"t": rgb}, ["info", "{t}"], 1, "t.png: this is a PNG image, not a map YAML file"),
    ("tile-as-map-check", {"t": rgb}, ["check", "{t}"], 1, "t.png: this is a PNG image, not a map YAML file"),
    ("grayscale", {"t": grayscale}, ["segment", "{t}", "-o", OUT], 1, "t.png: grayscale image (L)"),
    ("two-channel", {"t": two_channel}, ["segment", "{t}", "-o", OUT], 1, "t.png: grayscale image (LA)"),
    ("two-band-tif", {"t": two_band_tif}, ["build", "{t}", "-o", OUT], 1, "t.tif: 2-band raster"),
    ("16-bit-png", {"t": sixteen_bit}, ["segment", "{t}", "-o", OUT], 1, "t16.png: 16-bit PNG"),
    ("16-bit-tif", {"t": sixteen_bit_tif}, ["build", "{t}", "-o", OUT], 1, "band type ['uint16'] is not supported"),
    ("smaller-than-window", {"t": too_small}, ["build", "{t}", "-o", OUT], 1,
     "smaller than the 48x48 px descriptor window"),
    ("decompression-bomb", {"t": huge_declared}, ["segment", "{t}", "-o", OUT], 1,
     "declared size 100000x100000 px exceeds the limit"),
    ("model-corrupt", {"t": rgb, "m": bad_model}, ["segment", "{t}", "--model", "{m}", "-o", OUT], 1,
     "m.npz: not a readable model file"),
    ("model-version", {"t": rgb, "m": model_wrong_version}, ["build", "{t}", "--model", "{m}", "-o", OUT], 1,
     "model format version 3 is not supported"),
    ("model-missing", {"t": rgb}, ["build", "{t}", "--model", "nope.npz", "-o", OUT], 1,
     "nope.npz: no such model file"),
    ("mask-size", {"m": mask_wrong_size}, ["evaluate", str(SAMPLE), "{m}"], 1,
     "mask is 10x10 px but its tile is 800x800 px"),
    ("mask-values", {"m": mask_bad_values}, ["evaluate", str(SAMPLE), "{m}"], 1,
     "mask holds labels [7] outside {0, 1, 2, 3, 4, 255}"),
    ("map-missing-key", {"y": map_missing_key}, ["check", "{y}"], 1, "resolution"),
    ("map-origin", {"y": map_bad_origin}, ["plan", "{y}", "--start", "1", "1", "--goal", "2", "2"], 1,
     "origin: should have 3 elements, not 2"),
    ("map-image-outside", {"y": map_outside_image}, ["info", "{y}"], 1, "outside"),
    ("plan-start-outside", {"y": a_map}, ["plan", "{y}", "--start", "-5", "1", "--goal", "2", "2"], 1,
     "outside the map"),
    ("plan-nan", {"y": a_map}, ["plan", "{y}", "--start", "nan", "1", "--goal", "2", "2"], 2, "finite"),
    ("plan-negative-radius", {"y": a_map},
     ["plan", "{y}", "--start", "1", "1", "--goal", "2", "2", "--robot-radius", "-1"], 2, "--robot-radius"),
    ("plan-unreachable", {"y": a_map}, ["plan", "{y}", "--start", "1", "1", "--goal", "14", "5"], 1,
     "not reachable"),
    ("output-not-a-folder", {"t": rgb, "f": a_file}, ["segment", "{t}", "-o", "{f}"], 2, "is a file"),
    ("free-thresh-above-occupied", {"t": rgb},
     ["build", "{t}", "-o", OUT, "--free-thresh", "0.7", "--occupied-thresh", "0.6"], 2, "--free-thresh == 0.7"),
    ("threshold-out-of-range", {"t": rgb}, ["build", "{t}", "-o", OUT, "--occupied-thresh", "1.5"], 2,
     "--occupied-thresh == 1.5, must be <= 1"),
    ("bad-mode-choice", {"t": rgb}, ["train", "{t}:x", "-o", "m.npz", "--classes", "3"], 2, "'3' is not one of"),
    ("name-with-folder", {"t": rgb}, ["build", "{t}", "-o", OUT, "--name", "a/b"], 2, "--name == 'a/b'"),
    ("all-transparent", {"t": transparent}, ["build", "{t}", "-o", OUT], 1, "clear.png: no valid pixels"),
    ("rotated-geotiff", {"t": rotated_tif}, ["build", "{t}", "-o", OUT, "--origin", "1", "2"], 1,
     "rot.tif: rotated rasters are not supported"),
    ("east-to-west-geotiff", {"t": flipped_tif}, ["build", "{t}", "-o", OUT], 1,
     "flip.tif: east-to-west raster"),
    ("evaluate-all-void", {"m": void_mask}, ["evaluate", str(SAMPLE), "{m}"], 1, "no pixels to score"),
    ("train-one-class", {"m": one_class_mask}, ["train", str(SAMPLE) + ":{m}", "-o", OUT + "/m.npz"], 2,
     "cannot train"),
    ("train-negative-C", {}, ["train", f"{SAMPLE}:{MASK}", "-o", OUT + "/m.npz", "--C", "-1"], 2, "--C == -1.0"),
    ("train-infinite-smooth", {}, ["train", f"{SAMPLE}:{MASK}", "-o", OUT + "/m.npz", "--smooth", "inf"], 2,
     "--smooth == inf"),
    ("resolution-huge", {"t": rgb}, ["build", "{t}", "-o", OUT, "--resolution", "1000"], 1, "over the limit"),
    ("map-resolution-not-multiple", {"t": rgb}, ["build", "{t}", "-o", OUT, "--map-resolution", "0.3"], 2,
     "whole multiple"),
    ("mosaic-two-crs", {"d": sheets_two_crs}, ["build", "{d}", "-o", OUT], 1,
     "b.tif: CRS EPSG:25831 differs from"),
    ("mosaic-two-pixel-sizes", {"d": sheets_two_sizes}, ["build", "{d}", "-o", OUT], 1,
     "b.tif: pixel size 0.5 x 0.5 differs from"),
    ("mosaic-off-grid", {"d": sheets_off_grid}, ["build", "{d}", "-o", OUT], 1,
     "b.tif: its pixels are off"),
    ("mosaic-without-georeference", {"a": sheet_a, "b": bare_png}, ["build", "{a}", "{b}", "-o", OUT], 1,
     "bare.png: no georeference"),
    ("mosaic-empty-folder", {"d": empty_folder}, ["build", "{d}", "-o", OUT], 1,
     "none: the folder holds no raster"),
    ("mosaic-same-sheet-twice", {"a": sheet_a}, ["build", "{a}", "{a}", "-o", OUT], 1, "a.tif: given twice"),
    ("crs-geographic", {"t": geographic_tif}, ["build", "{t}", "-o", OUT], 1,
     "its CRS EPSG:4326 is geographic (degrees), not metres; reproject it"),
    ("crs-web-mercator", {"t": mercator_tif}, ["build", "{t}", "-o", OUT], 1,
     "its CRS EPSG:3857 is a Mercator projection"),
    ("crs-feet", {"t": feet_tif}, ["build", "{t}", "-o", OUT], 1, "has units of US survey foot, not metres"),
    ("crs-given-for-a-georeferenced-tile", {"a": sheet_a}, ["build", "{a}", "-o", OUT, "--crs", "EPSG:25830"], 2,
     "has its own CRS (EPSG:25830)"),
    ("crs-invalid", {"t": rgb}, ["build", "{t}", "-o", OUT, "--crs", "EPSG:999999"], 2,
     "--crs == 'EPSG:999999': not a CRS GDAL knows"),
    ("crs-geographic-for-a-bare-image", {"t": rgb},
     ["build", "{t}", "-o", OUT, "--resolution", "0.25", "--origin", "0", "0", "--crs", "EPSG:4326"], 1,
     "its CRS EPSG:4326 is geographic"),
    ("reproject-to-degrees", {"a": sheet_a}, ["build", "{a}", "-o", OUT, "--reproject", "EPSG:4326"], 2,
     "--reproject EPSG:4326 is geographic (degrees)"),
    ("reproject-a-png", {"t": bare_png}, ["build", "{t}", "-o", OUT, "--reproject", "EPSG:25830"], 1,
     "bare.png: --reproject reads GeoTIFF or VRT rasters"),
    ("model-is-a-map-yaml", {"t": rgb, "m": a_map}, ["segment", "{t}", "--model", "{m}", "-o", OUT], 1,
     "m.yaml: this is a map YAML file, not a model file"),
    ("model-is-an-image", {"t": rgb}, ["segment", "{t}", "--model", "{t}", "-o", OUT], 1,
     "t.png: this is a PNG image, not a model file"),
    ("rows-file-is-a-fifo", {"y": a_map, "r": fifo_rows}, ["check", "{y}", "--rows", "{r}"], 1,
     "rows.geojson: not a regular file"),
    # issue 23: misleading messages
    ("zero-pixel-size-world-file", {"t": zero_pixel_world_file}, ["build", "{t}", "-o", OUT], 1,
     "t.pgw: world file gives a pixel size of 0 x -0"),
    ("zero-pixel-size-world-file-segment", {"t": zero_pixel_world_file}, ["segment", "{t}", "-o", OUT], 1,
     "t.pgw: world file gives a pixel size of 0 x -0"),
    ("zero-pixel-size-geotiff", {"t": zero_pixel_tif}, ["build", "{t}", "-o", OUT], 1,
     "zero.tif: its georeference gives a pixel size of 0 x 0"),
    ("one-pixel-tile", {"t": one_px}, ["build", "{t}", "-o", OUT], 1,
     "t.png: tile of 1x1 px (at the model's 0.25 m/px) is smaller than the 48x48 px descriptor window"),
    ("two-pixel-tile", {"t": two_px}, ["build", "{t}", "-o", OUT, "--rows"], 1,
     "t.png: tile of 2x2 px (at the model's 0.25 m/px) is smaller than the 48x48 px descriptor window"),
    ("rows-400-digit-coordinate", {"y": a_map, "r": rows_400_digits}, ["check", "{y}", "--rows", "{r}"], 1,
     "rows.geojson: features[0]: a corridor needs a LineString of at least two finite points"),
    ("rows-5000-digit-coordinate", {"y": a_map, "r": rows_5000_digits}, ["check", "{y}", "--rows", "{r}"], 1,
     "rows.geojson: not valid JSON (a number with too many digits)"),
    ("vrt-missing-source", {"v": vrt_missing_source}, ["build", "{v}", "-o", OUT], 1,
     "gone.tif is missing: no such file"),
    ("rows-too-many-corridors", {"y": a_map, "r": rows_too_many_corridors}, ["check", "{y}", "--rows", "{r}"], 1,
     "rows.geojson: more than 100000 corridors"),
    ("sheet-size-one", {"t": rgb}, ["build", "{t}", "-o", OUT, "--sheet-size", "1"], 2,
     "--sheet-size == 1 would cut the 64 x 64 cell map into 4096 sheets, more than 256; give --sheet-size 4 or more"),
    ("workers-48", {"t": rgb}, ["build", "{t}", "-o", OUT, "--workers", "100000"], 2,
     "'--workers': 100000 is not in the range 1.."),
    ("jobs-300-digits", {"t": rgb}, ["build", "{t}", "-o", OUT, "--jobs", "9" * 300], 2,
     "'-j' / '--jobs': 99999999999999999999...(300 characters) is not in the range 1.."),
    ("sheet-size-300-digits", {"t": rgb}, ["build", "{t}", "-o", OUT, "--sheet-size", "9" * 300], 2,
     "'--sheet-size': 99999999999999999999...(300 characters) is not in the range 1..32767"),
    ("block-size-300-digits", {"t": rgb}, ["build", "{t}", "-o", OUT, "--block-size", "-" + "9" * 300], 2,
     "'--block-size': -9999999999999999999...(301 characters) is not in the range 512..32768"),
    ("window-300-digits", {}, ["train", f"{SAMPLE}:{MASK}", "-o", OUT + "/m.npz", "--window", "9" * 300], 2,
     "'--window': 99999999999999999999...(300 characters) is not in the range 8..512"),
    ("pairs-unbounded", {"y": a_map}, ["check", "{y}", "--pairs", "10001"], 2,
     "'--pairs': 10001 is not in the range 0..10000"),
    ("seed-5000-digits", {"y": a_map}, ["check", "{y}", "--seed", "9" * 5000], 2,
     "'--seed': 99999999999999999999...(5000 characters) is not a whole number"),
    ("scheduler-unclosed-ipv6", {"t": rgb}, ["build", "{t}", "-o", OUT, "--scheduler", "tcp://[::1"], 2,
     "--scheduler tcp://[::1: not an address (expected tcp://HOST:PORT)"),
    ("unknown-class-policy", {"t": rgb},
     ["build", "{t}", "-o", OUT, "--model", "vineyard-4class", "--occupied-classes", "vines"], 2,
     "unknown classes ['vines']"),
]


@pytest.mark.parametrize("case,makers,argv,status,message", CASES, ids=[c[0] for c in CASES])
def test_bad_input(tmp_path, case, makers, argv, status, message):
    made = {k: str(f(tmp_path)) for k, f in makers.items()}
    out = tmp_path / "out"
    args = [a.format(out=out, **made) for a in argv]
    before = {p for p in tmp_path.rglob("*")}
    r = CliRunner().invoke(main, args)
    assert r.exit_code == status, r.output
    assert not isinstance(r.exception, Exception) or isinstance(r.exception, SystemExit), r.exception
    assert "Traceback" not in r.output
    err_lines = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert len(err_lines) == 1, r.output
    assert message in err_lines[0]
    after = {p for p in tmp_path.rglob("*")}
    assert {p for p in after - before if p.is_file()} == set(), "no output may be written"
    assert after - before == set(), "no (empty) output folder may be left behind"


def test_existing_outputs_are_kept_without_overwrite(tmp_path):
    out = tmp_path / "out"
    t = rgb(tmp_path, (120, 120))
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(out)])
    assert r.exit_code == 0, r.output
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(out)])
    assert r.exit_code == 1 and "output exists; pass --overwrite" in r.output
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_real_process_exit_status_and_one_line(tmp_path):
    """Outside CliRunner: the installed command prints one line on stderr and exits 1."""
    # run from tmp_path: from the repository root the default -o maps is refused first (the shipped maps/)
    r = subprocess.run([sys.executable, "-m", "vinemap", "segment", str(tmp_path / "nope.png")],
                       capture_output=True, text=True, cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert r.stderr.strip().splitlines() == [f"Error: {tmp_path / 'nope.png'}: no such file"]
    assert r.stdout == ""


def test_rgba_alpha_is_nodata(tmp_path):
    """RGBA: pixels with alpha 0 are no-data (unknown in the map), others are classified."""
    from vinemap.io.mapfile import read_map

    img = np.array(Image.open(SAMPLE))[:160, :160]
    alpha = np.full(img.shape[:2], 255, np.uint8)
    alpha[:40, :50] = 0
    p = _png(tmp_path, np.dstack([img, alpha]), name="rgba.png")
    r = CliRunner().invoke(main, ["build", str(p), "-o", str(tmp_path / "o"), "--min-area", "0"])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "o" / "rgba.yaml")
    assert (m.grid[:40, :50] == -1).all()
    assert (m.grid[40:, :] != -1).mean() > 0.6


def test_palette_image_is_expanded(tmp_path):
    img = Image.open(SAMPLE).crop((0, 0, 128, 128)).convert("P", palette=Image.ADAPTIVE)
    p = tmp_path / "pal.png"
    img.save(p)
    from vinemap.io.image import read_tile

    t = read_tile(p)
    assert t.image.shape == (128, 128, 3) and t.valid.all()


def test_geotiff_nodata_is_masked(tmp_path):
    from vinemap.io.mapfile import read_map

    bands = _sample_bands(160).copy()
    bands[:, :30, :30] = 0
    p = _geotiff(tmp_path, bands, nodata=0)
    r = CliRunner().invoke(main, ["build", str(p), "-o", str(tmp_path / "o"), "--min-area", "0"])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "o" / "t.yaml")
    assert (m.grid[:30, :30] == -1).all()
    assert m.metadata.origin == (1000.0, 2000.0 - 160 * 0.25, 0.0)
    assert m.metadata.extras["crs"] == "EPSG:25830"


@pytest.mark.parametrize("command", ["build", "segment"])
def test_default_output_is_not_the_shipped_maps_folder(monkeypatch, command):
    """Run from the repository root, the default -o maps would write into the shipped maps/: refused in one
    line (exit 2, nothing written); -o maps given explicitly is the documented way to rebuild them."""
    from click.testing import CliRunner

    from conftest import ROOT, SAMPLE
    from vinemap.cli import main

    before = sorted(p.name for p in (ROOT / "maps").iterdir())
    monkeypatch.chdir(ROOT)
    r = CliRunner().invoke(main, [command, str(SAMPLE)])
    assert r.exit_code == 2, r.output
    assert "the default output folder maps/ is this repository's shipped maps/" in r.output
    assert "Traceback" not in r.output
    assert sorted(p.name for p in (ROOT / "maps").iterdir()) == before
    if command == "build":  # explicit: past this check, to the existing map
        r = CliRunner().invoke(main, [command, str(SAMPLE), "-o", "maps"])
        assert r.exit_code == 1 and "maps/sample_tile.yaml: output exists; pass --overwrite" in r.output


@pytest.mark.parametrize("how", [["-m", "vinemap"], ["-c", "from vinemap._entry import run; run()"]])
def test_ctrl_c_while_the_command_line_loads_is_one_line(how):
    """A Ctrl-C before the command line has loaded (its imports take a few tenths of a second) is 'interrupted'
    and exit 130, as later; it was a 30-line import traceback.  The interrupt is raised by the import itself."""
    hook = ("import builtins\n"
            "real = builtins.__import__\n"
            "def imp(name, globals=None, locals=None, fromlist=(), level=0):\n"
            "    if name == 'cli' and level == 1 or name == 'vinemap.cli':\n"
            "        raise KeyboardInterrupt\n"
            "    return real(name, globals, locals, fromlist, level)\n"
            "builtins.__import__ = imp\n")
    code = hook + ("import runpy; import sys; sys.argv = ['vinemap', '--help']; runpy.run_module('vinemap', "
                   "run_name='__main__')" if how[0] == "-m" else how[1])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 130, r.stderr
    assert r.stderr == "Error: interrupted\n" and r.stdout == ""


@pytest.mark.parametrize("value", ["inf", "1e400", "-inf", "nan", "9" * 300])
def test_bad_max_pixels_is_one_warning_not_a_traceback(tmp_path, value):
    """Issue 23: VINEMAP_MAX_PIXELS=inf (or 1e400) gave a traceback on every command, --help included; a bad
    value's warning was printed twice (at import and again at each map read), and a 300-digit value echoed."""
    import os

    env = dict(os.environ, VINEMAP_MAX_PIXELS=value)
    y = a_map(tmp_path)
    for argv in (["--help"], ["info", str(y)]):
        r = subprocess.run([sys.executable, "-m", "vinemap", *argv], capture_output=True, text=True, env=env)
        assert r.returncode == 0, r.stderr
        assert "Traceback" not in r.stderr
        if value == "9" * 300:  # a finite (huge) limit: no warning
            assert "VINEMAP_MAX_PIXELS" not in r.stderr
            continue
        warned = [ln for ln in r.stderr.splitlines() if "VINEMAP_MAX_PIXELS" in ln]
        if argv == ["--help"]:  # reads no raster, so loads no reader (vinemap.cli.COMMANDS): no limit to warn of
            assert not warned, r.stderr
            continue
        assert len(warned) == 1 and "not a finite positive number" in warned[0], r.stderr
        assert len(warned[0]) < 200


def test_failed_build_leaves_no_empty_output_folder(tmp_path, monkeypatch):
    """Issue 23: a build that failed while writing (here: disk full) left its new output folder behind."""
    import os

    from vinemap.io import atomic

    t = rgb(tmp_path, (64, 64))

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(tmp_path / "out" / "new")])
    assert r.exit_code == 1 and "No space left on device" in r.output, r.output
    assert "Traceback" not in r.output
    assert sorted(os.listdir(tmp_path)) == ["t.png"]
