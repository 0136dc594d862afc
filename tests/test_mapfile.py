"""Tests of vinemap.io.mapfile: map_server YAML + PGM writing and reading."""

import dataclasses
import hashlib
import os
import re
import struct
import tempfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from vinemap.errors import MapFormatError, OutputExistsError
from vinemap.io.mapfile import (
    MapMetadata,
    OccupancyMap,
    encode_pgm,
    map_yaml_text,
    read_map,
    write_map,
)

U, F, O = -1, 0, 100

BASE_KEYS = {
    "image": "m.pgm",
    "resolution": 0.05,
    "origin": [0.0, 0.0, 0.0],
    "negate": 0,
    "occupied_thresh": 0.65,
    "free_thresh": 0.196,
}


def pgm_bytes(pixels, *, magic=b"P5", maxval=255):
    """A PGM built by hand (not by encode_pgm)."""
    pixels = np.asarray(pixels, dtype=np.uint8)
    h, w = pixels.shape
    header = magic + b"\n# hand made\n" + f"{w} {h}\n{maxval}\n".encode()
    if magic == b"P2":
        return header + "\n".join(" ".join(str(v) for v in row) for row in pixels).encode() + b"\n"
    return header + pixels.tobytes()


def make_map(folder, pixels=None, *, image_bytes=None, name="m", **keys):
    """Write ``name.yaml`` (BASE_KEYS updated by *keys*) and its image; return the YAML path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    doc = {**BASE_KEYS, "image": f"{name}.pgm", **keys}
    if image_bytes is None and pixels is not None:
        image_bytes = pgm_bytes(pixels)
    if image_bytes is not None:
        (folder / doc["image"]).write_bytes(image_bytes)
    yaml_path = folder / f"{name}.yaml"
    yaml_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return yaml_path


# --------------------------------------------------------------------------- reading a hand-made map


@pytest.fixture
def hand_map(tmp_path):
    """A 10x10 map with known cells, built byte by byte."""
    pixels = np.full((10, 10), 254, np.uint8)
    pixels[0, 0] = 0  # top-left: occupied
    pixels[0, 9] = 205  # top-right: unknown
    pixels[9, 0] = 0  # bottom-left: occupied
    pixels[4, 5] = 0
    pixels[9, 9] = 205
    return make_map(tmp_path, pixels, origin=[10.0, 20.0, 0.0], resolution=0.5), pixels


def test_read_hand_made_map(hand_map):
    yaml_path, pixels = hand_map
    m = read_map(yaml_path)
    expected = np.zeros((10, 10), np.int8)
    expected[pixels == 0] = O
    expected[pixels == 205] = U
    np.testing.assert_array_equal(m.grid, expected)
    assert m.grid.dtype == np.int8
    assert m.shape == (10, 10) and m.width == 10 and m.height == 10
    assert m.metadata.resolution == 0.5
    assert m.metadata.origin == (10.0, 20.0, 0.0)
    assert m.yaml_path == yaml_path
    assert m.bounds == (10.0, 20.0, 15.0, 25.0)


def test_top_image_row_is_highest_y(hand_map):
    m = read_map(hand_map[0])
    x, y = m.xy(0, 0)  # occupied cell in PGM row 0
    assert m.grid[0, 0] == O
    assert (x, y) == (10.25, 24.75)
    _, ys = m.xy(np.arange(10), np.zeros(10, int))
    assert ys[0] == ys.max() and ys[-1] == ys.min() == 20.25
    assert m.rowcol(10.25, 24.75) == (0, 0)
    assert m.rowcol(10.0, 20.0) == (9, 0)  # the origin is the corner of the bottom-left cell


def test_occupancy_grid_data_starts_bottom_left(hand_map):
    m = read_map(hand_map[0])
    data = m.occupancy_grid_data()
    assert data.dtype == np.int8 and data.shape == (100,)
    assert data[0] == O  # bottom-left (image row 9, col 0)
    assert data[9] == U  # bottom-right (image row 9, col 9)
    assert data[99] == U  # top-right (image row 0, col 9)
    assert data[90] == O  # top-left
    assert data[5 + 10 * 5] == O  # column 5 of the 6th row from the bottom = image row 4
    np.testing.assert_array_equal(data.reshape(10, 10)[::-1], m.grid)


def test_xy_rowcol_inverse_and_contains():
    m = OccupancyMap(np.zeros((7, 5), np.int8), MapMetadata("m.pgm", 0.05, (419595.5, 4623566.5, 0.0)))
    rows, cols = np.meshgrid(np.arange(7), np.arange(5), indexing="ij")
    x, y = m.xy(rows, cols)
    r2, c2 = m.rowcol(x, y)
    np.testing.assert_array_equal(r2, rows)
    np.testing.assert_array_equal(c2, cols)
    assert m.contains(0, 0) and m.contains(6, 4)
    assert not m.contains(7, 0) and not m.contains(0, -1)
    np.testing.assert_array_equal(m.contains(np.array([-1, 0, 6, 7]), np.array([0, 0, 4, 4])),
                                  [False, True, True, False])
    assert m.rowcol(419595.5 - 0.01, 4623566.5 - 0.01) == (7, -1)  # off the map: caller checks contains
    with pytest.raises(MapFormatError):
        m.rowcol(np.nan, 0.0)


# --------------------------------------------------------------------------- reader semantics


@pytest.mark.parametrize(
    ("pixel", "expected"),
    [
        (0, O),
        (89, O),  # p = 166/255 = 0.651 > 0.65
        (90, U),  # p = 0.647
        (205, U),  # p = 50/255 = 0.19608 > 0.196: unknown
        (206, F),  # p = 0.1922 < 0.196
        (254, F),
        (255, F),
    ],
)
def test_read_default_thresholds_canonical_and_nearby(tmp_path, pixel, expected):
    m = read_map(make_map(tmp_path, [[pixel]]))
    assert m.grid[0, 0] == expected


@pytest.mark.parametrize(
    ("pixel", "expected"),
    [
        (101, O),  # p = 154/255 > 0.6
        (102, U),  # p = 153/255 == 0.6 exactly: not > (strict, ROS 1 / humble)
        (103, U),
        (203, U),
        (204, U),  # p = 51/255 == 0.2 exactly: not < (strict)
        (205, F),  # p = 50/255 < 0.2
    ],
)
def test_read_strict_comparisons_exactly_at_thresholds(tmp_path, pixel, expected):
    assert (255 - 102) / 255 == 0.6 and (255 - 204) / 255 == 0.2
    m = read_map(make_map(tmp_path, [[pixel]], occupied_thresh=0.6, free_thresh=0.2))
    assert m.grid[0, 0] == expected


def test_read_negate(tmp_path):
    m = read_map(make_map(tmp_path, [[0, 255, 1, 205, 102]], negate=1,
                          occupied_thresh=0.6, free_thresh=0.2))
    # negate: 1 -> p = value / 255
    np.testing.assert_array_equal(m.grid, [[F, O, F, O, U]])
    assert m.metadata.negate == 1


def test_read_ascii_p2_pgm(tmp_path):
    pixels = [[0, 254, 205], [254, 0, 254]]
    m = read_map(make_map(tmp_path, image_bytes=pgm_bytes(pixels, magic=b"P2")))
    np.testing.assert_array_equal(m.grid, [[O, F, U], [F, O, F]])


def test_read_pgm_with_small_maxval_is_stretched(tmp_path):
    # maxval 100: 100 is white (free), 0 black (occupied), 80 -> 204 (p = 0.2)
    m = read_map(make_map(tmp_path, image_bytes=pgm_bytes([[0, 100, 80]], maxval=100),
                          occupied_thresh=0.6, free_thresh=0.21))
    np.testing.assert_array_equal(m.grid, [[O, F, F]])


def _write_png(path, pixels):
    ok, data = cv2.imencode(".png", np.asarray(pixels))
    assert ok
    path.write_bytes(data.tobytes())


def test_read_colour_png_uses_channel_mean(tmp_path):
    (tmp_path / "m.png").parent.mkdir(exist_ok=True)
    bgr = np.zeros((1, 3, 3), np.uint8)
    bgr[0, 0] = (0, 0, 0)  # mean 0 -> occupied
    bgr[0, 1] = (255, 255, 252)  # mean 254 -> free
    bgr[0, 2] = (255, 255, 105)  # mean 205 -> unknown
    _write_png(tmp_path / "m.png", bgr)
    m = read_map(make_map(tmp_path, image="m.png"))
    np.testing.assert_array_equal(m.grid, [[O, F, U]])


def test_read_trinary_averages_alpha_in(tmp_path):
    bgra = np.zeros((1, 2, 4), np.uint8)
    bgra[0, 0] = (254, 254, 254, 254)  # mean 254 -> free
    bgra[0, 1] = (254, 254, 254, 0)  # mean 190.5, p = 0.25 -> unknown (alpha averaged in)
    _write_png(tmp_path / "m.png", bgra)
    m = read_map(make_map(tmp_path, image="m.png"))
    np.testing.assert_array_equal(m.grid, [[F, U]])


def test_read_scale_mode(tmp_path):
    # thresholds 0.6 / 0.2: pixel 153 -> p = 0.4, ratio 0.5, 99 * 0.5 = 49.5 -> 49 (truncated, ROS 1)
    m = read_map(make_map(tmp_path, [[0, 254, 153, 102, 204]], mode="scale",
                          occupied_thresh=0.6, free_thresh=0.2))
    np.testing.assert_array_equal(m.grid, [[O, F, 49, 99, 0]])


def test_read_scale_mode_alpha_zero_is_unknown(tmp_path):
    bgra = np.zeros((1, 5, 4), np.uint8)
    bgra[0, 0] = (153, 153, 153, 255)
    bgra[0, 1] = (153, 153, 153, 0)
    bgra[0, 2] = (204, 204, 204, 0)  # p == free_thresh: between (ratio 0), transparent -> unknown
    bgra[0, 3] = (0, 0, 0, 0)  # above occupied_thresh: alpha does not matter
    bgra[0, 4] = (254, 254, 254, 0)  # below free_thresh: alpha does not matter
    _write_png(tmp_path / "m.png", bgra)
    m = read_map(make_map(tmp_path, image="m.png", mode="scale", occupied_thresh=0.6, free_thresh=0.2))
    np.testing.assert_array_equal(m.grid, [[49, U, U, O, F]])


def test_read_raw_mode(tmp_path):
    m = read_map(make_map(tmp_path, [[0, 42, 100, 101, 255]], mode="raw"))
    np.testing.assert_array_equal(m.grid, [[0, 42, 100, U, U]])
    m = read_map(make_map(tmp_path, [[255, 213]], mode="raw", negate=1, name="n"))
    np.testing.assert_array_equal(m.grid, [[0, 42]])


def test_read_numbers_given_as_strings_like_yaml_cpp(tmp_path):
    path = make_map(tmp_path, [[0]])
    text = path.read_text().replace("resolution: 0.05", "resolution: 5e-2").replace("negate: 0", "negate: '0'")
    path.write_text(text)
    m = read_map(path)
    assert m.metadata.resolution == 0.05 and m.metadata.negate == 0


def test_read_keeps_extras_and_optional_mode(tmp_path):
    path = make_map(tmp_path, [[0]], crs="EPSG:25830", transform=[0.5, 0.0, 1.0, 0.0, -0.5, 2.0])
    m = read_map(path)
    assert m.metadata.mode == "trinary"
    assert m.metadata.extras == {"crs": "EPSG:25830", "transform": [0.5, 0.0, 1.0, 0.0, -0.5, 2.0]}


def test_read_absolute_image_path_inside_folder(tmp_path):
    make_map(tmp_path, [[0]])
    path = make_map(tmp_path, image=str(tmp_path / "m.pgm"), name="abs")
    assert read_map(path).grid[0, 0] == O


def test_read_image_outside_folder_allowed_on_request(tmp_path):
    (tmp_path / "outside.pgm").write_bytes(pgm_bytes([[0]]))
    path = make_map(tmp_path / "maps", image="../outside.pgm")
    with pytest.raises(MapFormatError, match="image"):
        read_map(path)
    assert read_map(path, allow_outside=True).grid[0, 0] == O


# --------------------------------------------------------------------------- bad maps: one table

DROP = object()

# (id, overrides of BASE_KEYS, or raw YAML text; regex the message must contain)
BAD_MAPS = [
    ("no-image", {"image": DROP}, "missing required key 'image'"),
    ("no-resolution", {"resolution": DROP}, "missing required key 'resolution'"),
    ("no-origin", {"origin": DROP}, "missing required key 'origin'"),
    ("no-negate", {"negate": DROP}, "missing required key 'negate'"),
    ("no-occupied", {"occupied_thresh": DROP}, "missing required key 'occupied_thresh'"),
    ("no-free", {"free_thresh": DROP}, "missing required key 'free_thresh'"),
    ("image-empty", {"image": ""}, "image"),
    ("image-not-string", {"image": 123}, "image"),
    ("image-missing", {"image": "nothere.pgm"}, "image: file not found: .*nothere.pgm"),
    ("image-outside", {"image": "../outside.pgm"}, "image: '../outside.pgm' resolves outside"),
    ("image-garbage", {"image": "garbage.pgm"}, "image: .*garbage.pgm is not a readable image"),
    ("image-truncated", {"image": "truncated.pgm"}, "image: .*truncated.pgm is not a readable image"),
    ("image-16bit", {"image": "deep.png"}, "image: .*uint16"),
    ("image-palette", {"image": "palette.png"}, "image: .*palette"),
    ("resolution-zero", {"resolution": 0}, "resolution: must be > 0, got 0"),
    ("resolution-negative", {"resolution": -1}, "resolution: must be > 0, got -1"),
    ("resolution-nan", {"resolution": float("nan")}, "resolution: must be a finite number"),
    ("resolution-text", {"resolution": "fine"}, "resolution: should be a number"),
    ("resolution-bool", {"resolution": True}, "resolution: should be a number"),
    ("resolution-list", {"resolution": [0.05]}, "resolution: should be a number"),
    ("origin-2", {"origin": [0.0, 0.0]}, "origin: should have 3 elements, not 2"),
    ("origin-4", {"origin": [0.0, 0.0, 0.0, 0.0]}, "origin: should have 3 elements, not 4"),
    ("origin-scalar", {"origin": 0.0}, "origin: should be a list"),
    ("origin-text", {"origin": [0.0, "east", 0.0]}, "origin: should be a number"),
    ("origin-inf", {"origin": [0.0, float("inf"), 0.0]}, "origin: y should be a finite number"),
    ("negate-true", {"negate": True}, "negate: must be the integer 0 or 1"),
    ("negate-2", {"negate": 2}, "negate: must be the integer 0 or 1"),
    ("negate-float", {"negate": 0.0}, "negate: must be the integer 0 or 1"),
    ("negate-text", {"negate": "no"}, "negate: should be an integer"),
    ("occupied-high", {"occupied_thresh": 1.5}, "occupied_thresh: must be in \\[0, 1\\]"),
    ("occupied-text", {"occupied_thresh": None}, "occupied_thresh: should be a number"),
    ("free-negative", {"free_thresh": -0.1}, "free_thresh: must be in \\[0, 1\\]"),
    ("free-above-occupied", {"free_thresh": 0.7}, "free_thresh: must be < occupied_thresh"),
    ("free-equals-occupied", {"free_thresh": 0.65}, "free_thresh: must be < occupied_thresh"),
    ("mode-case", {"mode": "Trinary"}, "mode: must be one of trinary, scale, raw"),
    ("mode-unknown", {"mode": "bogus"}, "mode: must be one of"),
    ("not-a-mapping", "- image\n- m.pgm\n", "should be a YAML mapping"),
    ("empty-file", "", "should be a YAML mapping"),
    ("bad-yaml", "image: [m.pgm\nresolution: 0.05\n", "not valid YAML"),
    ("resolution-400-digits", {"resolution": 10 ** 400}, r"resolution: must be a finite number, got 1000.*\(401 characters\)"),
    ("origin-400-digits", {"origin": [10 ** 400, 0.0, 0.0]}, r"origin: x should be a finite number, got 1000.*\(401 characters\)"),
    ("image-nul", {"image": "m\x00.pgm"}, "image: contains a NUL character"),
    # issue 23: a sparse file (a few bytes on disk, hundreds of MB long) was read whole before any check
    ("image-sparse-pgm", {"image": "sparse.pgm"},
     r"image: .*sparse.pgm is 200000000 bytes long, more than its declared 2x1 pixels need"),
    ("image-sparse-png", {"image": "sparse.png"},
     r"image: .*sparse.png is 200000000 bytes long, more than its declared 2x2 pixels need"),
    ("image-16bit-pgm", {"image": "deep.pgm"}, r"image: .*deep.pgm has maxval 65535; only 8-bit images"),
    ("image-sparse-unknown", {"image": "sparse.bin"},
     r"image: .*sparse.bin is 3000000000 bytes long, more than an image of the limit of 400000000 pixels"),
]


def _png_chunk(kind, data):
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _palette_png():
    ihdr = struct.pack(">IIBBBBB", 1, 1, 8, 3, 0, 0, 0)  # colour type 3: palette
    return (b"\x89PNG\r\n\x1a\n" + _png_chunk(b"IHDR", ihdr) + _png_chunk(b"PLTE", b"\x00\x00\x00")
            + _png_chunk(b"IDAT", zlib.compress(b"\x00\x00")) + _png_chunk(b"IEND", b""))


@pytest.fixture
def map_folder(tmp_path):
    folder = tmp_path / "maps"
    folder.mkdir()
    (folder / "m.pgm").write_bytes(pgm_bytes([[0, 254]]))
    (folder / "garbage.pgm").write_bytes(b"this is not an image")
    (folder / "truncated.pgm").write_bytes(b"P5\n4 4\n255\n\x00\x00")
    _write_png(folder / "deep.png", np.zeros((2, 2), np.uint16))
    (folder / "palette.png").write_bytes(_palette_png())
    (tmp_path / "outside.pgm").write_bytes(pgm_bytes([[0]]))
    # a 16-bit PGM of 50 MB: 2 bytes a pixel, not "longer than its declared size needs"
    head16 = b"P5\n5000 5000\n65535\n"
    (folder / "deep.pgm").write_bytes(head16)
    os.truncate(folder / "deep.pgm", len(head16) + 2 * 5000 * 5000)  # its zero samples: sparse
    for name, head, size in (("sparse.pgm", pgm_bytes([[0, 254]]), 200_000_000),
                             ("sparse.png", None, 200_000_000), ("sparse.bin", b"\x00" * 16, 3_000_000_000)):
        if head is None:
            _write_png(folder / name, np.zeros((2, 2), np.uint8))
        else:
            (folder / name).write_bytes(head)
        os.truncate(folder / name, size)  # sparse: nothing more on disk
    return folder


@pytest.mark.parametrize(("case", "overrides", "message"), BAD_MAPS, ids=[c[0] for c in BAD_MAPS])
def test_bad_maps_name_the_key(map_folder, case, overrides, message):
    yaml_path = map_folder / "bad.yaml"
    if isinstance(overrides, str):
        yaml_path.write_text(overrides)
    else:
        doc = {k: v for k, v in {**BASE_KEYS, **overrides}.items() if v is not DROP}
        yaml_path.write_text(yaml.safe_dump(doc))
    with pytest.raises(MapFormatError, match=message) as info:
        read_map(yaml_path)
    text = str(info.value)
    assert text.startswith(f"{yaml_path}: ")
    assert "\n" not in text


def test_missing_yaml_file(tmp_path):
    with pytest.raises(MapFormatError, match="not found"):
        read_map(tmp_path / "none.yaml")


# --------------------------------------------------------------------------- writing


UTM = MapMetadata("ignored.pgm", 0.05, (419595.5, 4623566.5, 0.0))


def test_pgm_bytes_header_and_values():
    grid = np.array([[O, F, U], [F, F, O]], np.int8)
    data = encode_pgm(grid, creator="vinemap 0.1.0")
    assert data == b"P5\n# CREATOR: vinemap 0.1.0\n3 2\n255\n" + bytes([0, 254, 205, 254, 254, 0])


def test_written_files_are_map_saver_style(tmp_path):
    grid = np.array([[O, F, U], [F, F, O]], np.int8)
    yaml_path, pgm_path = write_map(grid, UTM, tmp_path / "tile")
    data = pgm_path.read_bytes()
    # the PGM's name carries its generation tag: the first 8 hex digits of the SHA-256 of its bytes
    tag = hashlib.sha256(b".pgm\0%d\0" % len(data) + data).hexdigest()[:8]
    assert (yaml_path, pgm_path) == (tmp_path / "tile.yaml", tmp_path / f"tile.{tag}.pgm")
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"tile.{tag}.pgm", "tile.yaml"]
    lines = data.split(b"\n", 4)
    assert lines[0] == b"P5"
    assert lines[1].startswith(b"# CREATOR: ")
    assert lines[2:4] == [b"3 2", b"255"]
    assert lines[4] == bytes([0, 254, 205, 254, 254, 0])
    assert set(lines[4]) <= {0, 254, 205}

    text = yaml_path.read_text()
    assert text == (
        f"image: tile.{tag}.pgm\n"
        "mode: trinary\n"
        "resolution: 0.05\n"
        "origin: [419595.5, 4623566.5, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
    )
    doc = yaml.safe_load(text)
    assert doc == {"image": f"tile.{tag}.pgm", "mode": "trinary", "resolution": 0.05,
                   "origin": [419595.5, 4623566.5, 0.0], "negate": 0,
                   "occupied_thresh": 0.65, "free_thresh": 0.196}
    assert type(doc["negate"]) is int


@pytest.mark.parametrize("value", [419595.123, 4623566.0005, 1e-7, 123456789.987654, 5e20, 0.1 + 0.2])
def test_yaml_numbers_keep_every_digit_without_exponent(value):
    meta = MapMetadata("m.pgm", 0.05, (value, -value, 0.0))
    text = map_yaml_text(meta)
    origin_line = next(line for line in text.splitlines() if line.startswith("origin:"))
    assert "e" not in origin_line.lower()
    assert yaml.safe_load(text)["origin"] == [value, -value, 0.0]


def test_extras_written_after_standard_keys(tmp_path):
    meta = MapMetadata("m.pgm", 0.5, (1.0, 2.0, 0.0),
                       extras={"crs": "EPSG:25830", "transform": (0.5, 0.0, 1.0, 0.0, -0.5, 3.0)})
    yaml_path, pgm = write_map(np.zeros((2, 2), np.int8), meta, tmp_path / "m")
    text = yaml_path.read_text()
    assert text.endswith("free_thresh: 0.196\ncrs: EPSG:25830\ntransform: [0.5, 0.0, 1.0, 0.0, -0.5, 3.0]\n")
    assert read_map(yaml_path).metadata == dataclasses.replace(meta, image=pgm.name)


@pytest.mark.parametrize(
    "extras",
    [
        {"crs": "EPSG:25830"},
        {"crs": 'PROJCS["ETRS89 / UTM zone 30N",GEOGCS["ETRS89"]]', "note": "two\nlines"},
        {"georef": {"crs": "EPSG:25830", "transform": [0.5, 0.0, 1.0, 0.0, -0.5, 3.0]}, "empty": []},
    ],
)
def test_extras_round_trip(tmp_path, extras):
    meta = MapMetadata("m.pgm", 0.5, (1.0, 2.0, 0.0), extras=extras)
    yaml_path, pgm = write_map(np.zeros((2, 2), np.int8), meta, tmp_path / "m")
    assert read_map(yaml_path).metadata.extras == extras
    assert yaml_path.read_text().startswith(f"image: {pgm.name}\nmode: trinary\n")


def test_round_trip_known_grid(tmp_path):
    grid = np.zeros((10, 10), np.int8)
    grid[0, :] = O
    grid[:, 3] = U
    grid[7, 8] = O
    yaml_path, pgm_path = write_map(grid, UTM, tmp_path / "tile")
    m = read_map(yaml_path)
    np.testing.assert_array_equal(m.grid, grid)
    assert m.metadata.origin == (419595.5, 4623566.5, 0.0)
    assert m.metadata.image == pgm_path.name
    # written again from what was read: the same bytes under the same names
    yaml2, pgm2 = write_map(m.grid, m.metadata, tmp_path / "again" / "tile")
    assert yaml2.read_bytes() == yaml_path.read_bytes()
    assert pgm2.name == pgm_path.name and pgm2.read_bytes() == pgm_path.read_bytes()


def test_identical_input_gives_identical_bytes(tmp_path):
    grid = np.random.default_rng(1).choice(np.array([U, F, O], np.int8), size=(13, 17))
    a = write_map(grid, UTM, tmp_path / "a" / "map")
    b = write_map(grid, UTM, tmp_path / "b" / "map")
    for pa, pb in zip(a, b):
        assert pa.read_bytes() == pb.read_bytes()


def test_stem_suffix_is_dropped(tmp_path):
    yaml_path, pgm_path = write_map(np.zeros((1, 1), np.int8), UTM, tmp_path / "tile.yaml")
    assert yaml_path.name == "tile.yaml" and re.fullmatch(r"tile\.[0-9a-f]{8}\.pgm", pgm_path.name)


@settings(max_examples=40, deadline=None)
@given(
    grid=hnp.arrays(np.int8, hnp.array_shapes(min_dims=2, max_dims=2, max_side=12),
                    elements=st.sampled_from([U, F, O])),
    x=st.floats(-1e7, 1e7, allow_nan=False),
    y=st.floats(-1e7, 1e7, allow_nan=False),
    resolution=st.floats(1e-3, 100.0),
)
def test_round_trip_property(grid, x, y, resolution):
    meta = MapMetadata("m.pgm", resolution, (x, y, 0.0))
    with tempfile.TemporaryDirectory() as folder:
        yaml_path, _ = write_map(grid, meta, Path(folder) / "m")
        m = read_map(yaml_path)
    np.testing.assert_array_equal(m.grid, grid)
    assert m.metadata.resolution == resolution
    assert m.metadata.origin == (x + 0.0, y + 0.0, 0.0)


@pytest.mark.parametrize("shape", [(1, 32768), (32768, 1)])
def test_too_large_grid_refused(tmp_path, shape):
    with pytest.raises(MapFormatError, match="32767.*--map-resolution"):
        write_map(np.zeros(shape, np.int8), UTM, tmp_path / "big")
    assert list(tmp_path.iterdir()) == []


def test_largest_allowed_width_written(tmp_path):
    yaml_path, _ = write_map(np.zeros((1, 32767), np.int8), UTM, tmp_path / "wide")
    assert read_map(yaml_path).width == 32767


def test_existing_outputs_not_overwritten(tmp_path):
    first = np.zeros((3, 3), np.int8)
    yaml_path, pgm_path = write_map(first, UTM, tmp_path / "m")
    before = (yaml_path.read_bytes(), pgm_path.read_bytes())
    with pytest.raises(OutputExistsError):
        write_map(np.full((3, 3), O, np.int8), UTM, tmp_path / "m")
    assert (yaml_path.read_bytes(), pgm_path.read_bytes()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [pgm_path.name, "m.yaml"]  # no temporaries left

    pgm_path.unlink()  # only the YAML exists: still refused, nothing written
    with pytest.raises(OutputExistsError):
        write_map(first, UTM, tmp_path / "m")
    assert not pgm_path.exists()

    write_map(np.full((3, 3), O, np.int8), UTM, tmp_path / "m", overwrite=True)
    np.testing.assert_array_equal(read_map(yaml_path).grid, np.full((3, 3), O))


@pytest.mark.parametrize(
    ("grid", "meta", "message"),
    [
        (np.full((2, 2), 50, np.int8), UTM, "grid: cell values"),
        (np.full((2, 2), 255, np.uint8), UTM, "grid: cell values"),  # 255 is not -1
        (np.zeros((2, 2), np.float32), UTM, "grid: should be an integer"),
        (np.zeros((0, 3), np.int8), UTM, "grid: should have at least one"),
        (np.zeros(4, np.int8), UTM, "grid: should be a 2-D"),
        (np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 0.05, (0, 0, 0), mode="scale"), "mode"),
        (np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 0.05, (0, 0, 0), negate=1), "negate"),
        (np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 0.05, (0, 0, 0.5)), "origin: yaw"),
        (np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 0.05, (0, 0, 0), free_thresh=0.25), "free_thresh"),
        (np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 1e-7, (0, 0, 0)), "resolution"),
    ],
)
def test_write_map_refuses_unportable_input(tmp_path, grid, meta, message):
    with pytest.raises(MapFormatError, match=message):
        write_map(grid, meta, tmp_path / "m")
    assert list(tmp_path.iterdir()) == []


def test_metadata_is_frozen_and_normalised():
    meta = MapMetadata("m.pgm", 1, [np.float64(1.5), 2, -0.0], extras={"t": np.arange(2)})
    assert meta.resolution == 1.0 and isinstance(meta.resolution, float)
    assert meta.origin == (1.5, 2.0, 0.0) and type(meta.origin[0]) is float
    assert meta.extras == {"t": [0, 1]}
    with pytest.raises(AttributeError):
        meta.resolution = 2.0  # type: ignore[misc]
    with pytest.raises(MapFormatError, match="extras: 'mode' is a standard map key"):
        MapMetadata("m.pgm", 1, (0, 0, 0), extras={"mode": "raw"})


def _image_loader_cpp(pixel, *, mode, negate, occ_th, free_th):
    """ROS 1 image_loader.cpp for one pixel, transcribed literally (the reference)."""
    n_channels = len(pixel)
    has_alpha = n_channels == 4
    avg_channels = n_channels if (mode == "trinary" or not has_alpha) else n_channels - 1
    color_avg = sum(int(c) for c in pixel[:avg_channels]) / float(avg_channels)
    alpha = 1 if n_channels == 1 else int(pixel[-1])
    if negate:
        color_avg = 255 - color_avg
    if mode == "raw":
        value = int(color_avg)
        return value if 0 <= value <= 100 else -1  # vinemap: out-of-range raw values -> unknown
    occ = (255 - color_avg) / 255.0
    if occ > occ_th:
        return 100
    if occ < free_th:
        return 0
    if mode == "trinary" or (has_alpha and alpha < 1.0):
        return -1
    return int(99 * ((occ - free_th) / (occ_th - free_th)))


@settings(max_examples=30, deadline=None)
@given(
    channels=st.sampled_from([1, 3, 4]),
    mode=st.sampled_from(["trinary", "scale", "raw"]),
    negate=st.sampled_from([0, 1]),
    thresholds=st.sampled_from([(0.65, 0.196), (0.6, 0.2), (0.9, 0.05)]),
    seed=st.integers(0, 2**32 - 1),
)
def test_reader_matches_image_loader_cpp(channels, mode, negate, thresholds, seed):
    from vinemap.io.mapfile import _pixels_to_grid

    rng = np.random.default_rng(seed)
    pixels = rng.integers(0, 256, size=(6, 7, channels), dtype=np.uint8)
    pixels[0, :, -1] = 0  # some fully transparent pixels
    occ_th, free_th = thresholds
    meta = MapMetadata("m.png", 1.0, (0, 0, 0), negate=negate, occupied_thresh=occ_th,
                       free_thresh=free_th, mode=mode)
    grid = _pixels_to_grid(pixels[:, :, 0] if channels == 1 else pixels, meta)
    expected = [[_image_loader_cpp(px, mode=mode, negate=negate, occ_th=occ_th, free_th=free_th)
                 for px in row] for row in pixels]
    np.testing.assert_array_equal(grid, expected)


_HEAD = "image: m.pgm\nresolution: 0.5\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"


@pytest.mark.parametrize("extra, message", [
    ("a: &a [1,1,1,1,1,1,1,1,1]\nb: &b [*a,*a,*a,*a,*a,*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b,*b,*b,*b,*b,*b]\n",
     "more than 16 YAML aliases"),
    ("x: &x [*x]\n", r"the YAML alias \*x refers to itself"),
    ("x: " + "[" * 100 + "1" + "]" * 100 + "\n", "YAML nested over 32 levels"),
    # within the alias limit, but 16 aliases over four levels of a 1000-value list: 4 million values
    ("a: &a [" + "1," * 999 + "1]\nb: &b [*a,*a,*a,*a]\nc: &c [*b,*b,*b,*b]\nd: &d [*c,*c,*c,*c]\n"
     "e: [*d,*d,*d,*d]\n", r"over 10000 YAML values \(aliases expanded\)"),
    ("a: [" + "0," * 20000 + "0]\n", "over 10000 YAML values"),
])
def test_yaml_bombs_are_refused_before_construction(tmp_path, extra, message):
    """Billion laughs, a self-referencing alias and deep nesting under an extra key."""
    import time

    from PIL import Image

    Image.fromarray(np.full((4, 4), 254, np.uint8)).save(tmp_path / "m.pgm")
    (tmp_path / "m.yaml").write_text(_HEAD + extra)
    t0 = time.perf_counter()
    with pytest.raises(MapFormatError, match=message):
        read_map(tmp_path / "m.yaml")
    assert time.perf_counter() - t0 < 5


def test_map_readers_take_regular_files_only(tmp_path):
    import os

    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(MapFormatError, match="not a regular file"):
        read_map(fifo)  # would block forever on open() + read
    zero = tmp_path / "zero.yaml"
    zero.symlink_to("/dev/zero")
    with pytest.raises(MapFormatError, match="not a regular file"):
        read_map(zero)  # would read until memory runs out
    big = tmp_path / "big.yaml"
    big.write_bytes(_HEAD.encode() + b"# " + b"x" * (2 << 20) + b"\n")
    with pytest.raises(MapFormatError, match="over the 1048576-byte limit"):
        read_map(big)


def test_map_image_pixel_limit_is_checked_before_decoding(tmp_path, monkeypatch):
    from PIL import Image

    Image.fromarray(np.full((300, 400), 254, np.uint8)).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_text(_HEAD.replace("m.pgm", "m.png"))
    monkeypatch.setenv("VINEMAP_MAX_PIXELS", "100000")
    with pytest.raises(MapFormatError, match="declares 400x300 pixels, over the limit of 100000"):
        read_map(tmp_path / "m.yaml")
    monkeypatch.setenv("VINEMAP_MAX_PIXELS", "120000")
    assert read_map(tmp_path / "m.yaml").grid.shape == (300, 400)


def test_a_map_replaced_while_it_is_read_is_read_from_its_new_yaml(tmp_path, monkeypatch):
    """Issue 23: a reader racing `build --overwrite` (read_map: info, check, plan) could open the old YAML and
    find its image already removed (3 of 2,575 reads). A YAML replaced meanwhile is read again."""
    import vinemap.io.mapfile as mapfile

    old_grid, new_grid = np.zeros((4, 5), np.int8), np.full((4, 5), 100, np.int8)
    yaml_path, old_pgm = write_map(old_grid, MapMetadata("m.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "m")
    real = mapfile._load_pixels
    raced = []

    def load_after_a_writer(where, image_path):
        if not raced:  # between this reader's YAML and its image, a writer replaces the map
            raced.append(write_map(new_grid, MapMetadata("m.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "m",
                                   overwrite=True))
            assert not old_pgm.exists()
        return real(where, image_path)

    monkeypatch.setattr(mapfile, "_load_pixels", load_after_a_writer)
    m = read_map(yaml_path)
    assert raced and (m.grid == new_grid).all()
    old_pgm_missing = tmp_path / "gone.yaml"  # a YAML that names a missing image still says so
    old_pgm_missing.write_text(yaml_path.read_text().replace(raced[0][1].name, "nope.pgm"))
    with pytest.raises(MapFormatError, match="image: file not found"):
        read_map(old_pgm_missing)
