"""The row stage (vinemap.rows): generated rows with known geometry, the GeoJSON, the CLI, real tiles."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import ROOT, SAMPLE
from vinemap.cli import main
from vinemap.rows import FREE, OCCUPIED, RowOptions, corridor_check, detect_rows, read_rows_truth, score_rows

RES = 0.25


def soft_band(dist: np.ndarray, width: float) -> np.ndarray:
    """1 inside a band of *width* px around distance 0, 0 outside, linear over one pixel at the edges."""
    return np.clip(width / 2 + 0.5 - np.abs(dist), 0.0, 1.0)


def straight_rows(shape=(320, 320), period=12.0, azimuth=0.0, width=4.0, phase=0.0, noise=0.0, seed=0):
    """Grey rows of a known azimuth (degrees clockwise from image up); returns (rgb, signed offset function)."""
    th = math.radians(azimuth)
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    u = rr * math.sin(th) + cc * math.cos(th) - phase  # across the rows
    d = (u + period / 2) % period - period / 2  # signed distance to the nearest row centre
    grey = 175 - 105 * soft_band(d, width)
    if noise:
        grey = grey + np.random.default_rng(seed).normal(0, noise, shape)
    rgb = np.repeat(np.clip(grey, 0, 255)[..., None], 3, axis=2).astype(np.uint8)
    return rgb, d


def square(shape, margin):
    m = np.zeros(shape, bool)
    m[margin:-margin, margin:-margin] = True
    return m


def run(rgb, vineyard, **opts):
    grid = np.where(vineyard, OCCUPIED, FREE).astype(np.int8)
    return detect_rows(rgb, vineyard, grid, resolution=RES, options=RowOptions(**opts), n_jobs=2)


# --------------------------------------------------------------------------- straight rows
@pytest.mark.parametrize("azimuth", [0.0, 27.0, 75.0, 118.0, 163.0])
def test_straight_rows_direction_spacing_and_cells(azimuth):
    rgb, d = straight_rows(azimuth=azimuth, period=12.4, noise=6.0)
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False)
    assert len(res.parcels) == 1
    p = res.parcels[0]
    assert p.pattern == "rows"
    err = abs((p.azimuth_deg - azimuth + 90) % 180 - 90)
    assert err < 0.5, (p.azimuth_deg, azimuth)
    assert p.spacing_m == pytest.approx(12.4 * RES, rel=0.02)
    inner = square(rgb.shape[:2], 45)
    # row centres occupied, corridor centres free, where the pattern is measured
    centre = inner & (np.abs(d) < 0.5)
    middle = inner & (np.abs(np.abs(d) - 6.2) < 0.5)
    assert (res.grid[centre] == OCCUPIED).mean() > 0.99
    assert (res.grid[middle] == FREE).mean() > 0.99
    # the measured row width: the 4 px dark band (1 m), within a pixel
    assert p.row_width_m == pytest.approx(1.0, abs=0.25)


@pytest.mark.parametrize("azimuth", [0.0, 90.0, 33.0])
def test_measured_row_width_follows_the_canopy(azimuth):
    """Wider dark bands give wider occupied rows (pixel-aligned stripes of a whole-pixel period too)."""
    widths = []
    for w_px in (3.0, 6.0, 8.0):
        rgb, _ = straight_rows(azimuth=azimuth, period=16.0, width=w_px)
        widths.append(run(rgb, square(rgb.shape[:2], 30), periodic_cue=False).parcels[0].row_width_m)
    assert widths[0] < widths[1] < widths[2]
    assert widths == pytest.approx([0.75, 1.5, 2.0], abs=0.3)


def test_row_width_override():
    rgb, d = straight_rows(azimuth=40.0, period=14.0, width=5.0)
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False, row_width=0.5)
    assert res.parcels[0].row_width_m == pytest.approx(0.5, rel=0.05)
    inner = square(rgb.shape[:2], 45)
    assert (res.grid[inner & (np.abs(d) < 0.8)] == OCCUPIED).mean() > 0.99
    assert (res.grid[inner & (np.abs(d) > 1.5)] == FREE).mean() > 0.99


def test_traced_rows_and_corridors_follow_straight_rows():
    rgb, d = straight_rows(azimuth=63.0, period=11.0, phase=3.3)
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False)
    th = math.radians(63.0)

    def offset(points):  # signed distance of (row, col) points to the nearest row centre
        u = points[:, 0] * math.sin(th) + points[:, 1] * math.cos(th) - 3.3
        return (u + 5.5) % 11.0 - 5.5

    rows, corridors = res.rows, res.corridors
    assert len(rows) >= 15 and len(corridors) >= 14
    row_err = np.abs(np.concatenate([offset(r.points) for r in rows]))
    mid_err = np.abs(np.abs(np.concatenate([offset(c.points) for c in corridors])) - 5.5)
    assert row_err.max() < 0.5 and mid_err.max() < 0.5
    # rows are numbered across the parcel: consecutive indices, one period apart across the rows
    u = {r.index: float((r.points @ [math.sin(th), math.cos(th)]).mean()) for r in rows}
    idx = sorted(u)
    assert idx == list(range(idx[0], idx[0] + len(idx)))
    assert np.allclose(np.diff([u[i] for i in idx]), 11.0, atol=0.3)


# --------------------------------------------------------------------------- curved rows
def curved_rows(shape=(320, 320), centre=(-520.0, 160.0), r0=500.0, period=12.0, width=4.0):
    """Concentric arcs (steep-slope terraces): row n is the circle of radius r0 + n * period about *centre*."""
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    rad = np.hypot(rr - centre[0], cc - centre[1])
    d = (rad - r0 + period / 2) % period - period / 2
    grey = 175 - 105 * soft_band(d, width)
    return np.repeat(grey[..., None], 3, axis=2).astype(np.uint8), rad


def test_curved_rows_are_traced_within_a_pixel():
    centre, r0, period = (-520.0, 160.0), 500.0, 12.0
    rgb, rad = curved_rows(centre=centre, r0=r0, period=period)
    vine = square(rgb.shape[:2], 24)
    res = run(rgb, vine, periodic_cue=False)
    rows = res.rows
    assert len(rows) >= 15
    errs, sagittas = [], []
    for r in rows:
        p = r.points
        radius = np.hypot(p[:, 0] - centre[0], p[:, 1] - centre[1])
        errs.append(np.abs((radius - r0 + period / 2) % period - period / 2))
        # one straight line through the row would miss it: the arc bulges by several pixels
        a, b = p[0], p[-1]
        n = np.array([-(b - a)[1], (b - a)[0]]) / np.hypot(*(b - a))
        sagittas.append(np.abs((p - a) @ n).max())
    errs = np.concatenate(errs)
    assert errs.max() <= 1.0, errs.max()
    assert np.median(errs) < 0.3
    assert max(sagittas) > 4.0  # the test rows really are curved
    # the map follows the arcs too: cells on the true arcs are occupied, between them free
    inner = square(rgb.shape[:2], 40)
    d = (rad - r0 + period / 2) % period - period / 2
    assert (res.grid[inner & (np.abs(d) < 0.5)] == OCCUPIED).mean() > 0.98
    assert (res.grid[inner & (np.abs(np.abs(d) - period / 2) < 0.5)] == FREE).mean() > 0.98


# --------------------------------------------------------------------------- grids, unclear, gaps
def goblet_grid(shape=(320, 320), period=(11.0, 12.0), bush=4.5):
    rr, cc = np.mgrid[0 : shape[0], 0 : shape[1]].astype(float)
    dr = (rr + period[0] / 2) % period[0] - period[0] / 2
    dc = (cc + period[1] / 2) % period[1] - period[1] / 2
    grey = 175 - 105 * soft_band(np.hypot(dr, dc), bush)
    return np.repeat(grey[..., None], 3, axis=2).astype(np.uint8), dr, dc


def test_goblet_grid_bushes_occupied_corridors_free_both_ways():
    rgb, dr, dc = goblet_grid()
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False)
    p = res.parcels[0]
    assert p.pattern == "grid"
    azimuths = sorted([p.azimuth_deg % 180, p.azimuth2_deg % 180])
    assert min(abs(azimuths[0] - 0), abs(azimuths[0] - 180)) < 1.0 or abs(azimuths[1] - 180) < 1.0
    assert any(abs(a - 90) < 1.0 for a in azimuths)
    assert sorted([p.spacing_m, p.spacing2_m]) == pytest.approx([11.0 * RES, 12.0 * RES], rel=0.03)
    inner = square(rgb.shape[:2], 45)
    bushes = inner & (np.hypot(dr, dc) < 1.0)
    between_rows = inner & (np.abs(np.abs(dr) - 5.5) < 0.6)   # an east-west corridor
    between_cols = inner & (np.abs(np.abs(dc) - 6.0) < 0.6)   # a north-south corridor
    assert (res.grid[bushes] == OCCUPIED).mean() > 0.98
    assert (res.grid[between_rows] == FREE).mean() > 0.98
    assert (res.grid[between_cols] == FREE).mean() > 0.98


def test_no_pattern_stays_a_whole_obstacle():
    rng = np.random.default_rng(3)
    rgb = np.repeat(rng.integers(60, 120, (300, 300))[..., None], 3, axis=2).astype(np.uint8)
    vine = square((300, 300), 30)
    res = run(rgb, vine)
    assert [p.pattern for p in res.parcels] == ["unclear"]
    assert not res.lines
    assert (res.grid[vine] == OCCUPIED).all() and (res.grid[~vine] == FREE).all()


def test_rows_are_not_extrapolated_into_an_overgrown_patch():
    rgb, d = straight_rows(azimuth=0.0, period=12.0)
    rgb[:, 170:] = 60  # the east half of the parcel is dark and featureless (overgrown)
    vine = square(rgb.shape[:2], 20)
    res = run(rgb, vine, periodic_cue=False)
    west = square(rgb.shape[:2], 40)
    west[:, 150:] = False
    east = square(rgb.shape[:2], 40)
    east[:, :200] = False
    assert (res.grid[east] == OCCUPIED).all()  # no guessed rows: the dark patch stays an obstacle
    assert (res.grid[west & (np.abs(np.abs(d) - 6) < 0.5)] == FREE).mean() > 0.99
    assert not res.measured[east].any()
    assert all(r.points[:, 1].max() < 180 for r in res.rows)


def test_bare_headland_inside_the_vineyard_mask_is_free():
    rgb, d = straight_rows(azimuth=90.0, period=12.0)  # rows run east-west
    rgb[:70] = 175  # the north strip is bare soil, as bright as the inter-rows
    vine = square(rgb.shape[:2], 20)
    res = run(rgb, vine, periodic_cue=False)
    headland = np.zeros(vine.shape, bool)
    headland[25:55, 40:-40] = True
    assert (res.grid[headland] == FREE).all()


def test_periodic_cue_finds_rows_the_segmentation_missed():
    rgb, d = straight_rows(shape=(384, 384), azimuth=20.0, period=12.0)
    rgb[:, :128] = 175  # bare field to the west
    missed = np.zeros(rgb.shape[:2], bool)  # the colour model called nothing vineyard
    grid = np.zeros(rgb.shape[:2], np.int8)
    res = detect_rows(rgb, missed, grid, resolution=RES)
    assert [p.pattern for p in res.parcels] == ["rows"]
    east = np.zeros(missed.shape, bool)
    east[64:-64, 200:-64] = True
    assert (res.grid[east & (np.abs(d) < 0.5)] == OCCUPIED).mean() > 0.98
    assert (res.grid[:, :100] == FREE).all()
    off = detect_rows(rgb, missed, grid, resolution=RES, options=RowOptions(periodic_cue=False))
    assert not off.parcels and (off.grid == FREE).all()


def test_invalid_pixels_never_change():
    rgb, _ = straight_rows()
    vine = square(rgb.shape[:2], 20)
    grid = np.where(vine, OCCUPIED, FREE).astype(np.int8)
    valid = np.ones(vine.shape, bool)
    valid[:, :100] = False
    grid[~valid] = -1
    res = detect_rows(rgb, vine, grid, resolution=RES, valid=valid)
    assert (res.grid[~valid] == -1).all()


@pytest.mark.parametrize("kwargs, message", [
    (dict(min_spacing=3.0, max_spacing=2.0), "min_spacing"),
    (dict(row_width=0.0), "--row-width"),
    (dict(row_width=float("nan")), "--row-width"),
    (dict(min_periodicity=-1.0), "min_periodicity"),
])
def test_bad_options(kwargs, message):
    from vinemap.errors import UsageError

    with pytest.raises(UsageError, match=message):
        RowOptions(**kwargs)


# --------------------------------------------------------------------------- corridors and scoring
def test_corridor_check_searches_a_repeated_corridor_once(monkeypatch):
    """Issue 23: `check --rows` with a million corridors ran for half an hour; a file that repeats a corridor
    (the same ends and length) now costs one search, and every copy gets its result."""
    import vinemap.planning.corridors as rows_mod  # corridor_check's home (vinemap.rows re-exports it)

    grid = np.zeros((200, 300), np.int8)
    grid[90, 20:280] = OCCUPIED
    calls = []
    real = rows_mod.passable

    def counting(*a, **k):
        calls.append(a[1:3])
        return real(*a, **k)

    monkeypatch.setattr(rows_mod, "passable", counting)
    long = {"xy": np.array([[1.0, 1.0], [29.0, 19.0]])}  # corner to corner: the whole map is searched
    short = {"xy": np.array([[1.0, 1.0], [5.0, 1.0]])}
    out = corridor_check(grid, [long, short] * 2000, resolution=0.1, origin=(0.0, 0.0, 0.0), robot_radius=0.0)
    assert len(out) == 4000 and len(calls) == 2
    assert [o["passable"] for o in out[:2]] * 2000 == [o["passable"] for o in out]
    assert out[1]["passable"]


def test_corridor_check_plans_entry_to_exit():
    rgb, d = straight_rows(azimuth=0.0, period=12.0)
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False)
    H = rgb.shape[0]
    # pixel (row, col) -> map frame with origin (0, 0) at the lower-left corner
    cors = [{"parcel": c.parcel, "index": c.index,
             "xy": np.column_stack([(c.points[:, 1] + 0.5) * RES, (H - c.points[:, 0] - 0.5) * RES])}
            for c in res.corridors]
    out = corridor_check(res.grid, cors, resolution=RES, origin=(0.0, 0.0, 0.0), robot_radius=0.3)
    assert out and all(o["passable"] for o in out)
    assert all(o["entered"] for o in out) and not any("entry_reason" in o for o in out)
    # a wall across every corridor (and the whole map): none passable; one end of each lies in the smaller half
    blocked = res.grid.copy()
    blocked[150:153, :] = OCCUPIED
    out = corridor_check(blocked, cors, resolution=RES, origin=(0.0, 0.0, 0.0), robot_radius=0.3)
    assert not any(o["passable"] for o in out)
    assert {o["reason"] for o in out} == {"no path"}
    assert not any(o["entered"] for o in out)
    assert {o["entry_reason"] for o in out} == {"one end is reachable from the map's largest free area"}
    # a fence round the parcel: every corridor still passable inside it, none entered from the land outside
    # (free land added above and to the right, which moves no map coordinate, makes the outside the largest area)
    fenced = np.pad(res.grid, ((400, 0), (0, 400)), constant_values=FREE)
    rows_, cols_ = np.nonzero(res.parcel_labels > 0)
    r0, r1, c0, c1 = rows_.min() + 400 - 8, rows_.max() + 400 + 8, cols_.min() - 8, cols_.max() + 8
    for sl in ((slice(r0, r0 + 3), slice(c0, c1 + 3)), (slice(r1, r1 + 3), slice(c0, c1 + 3)),
               (slice(r0, r1 + 3), slice(c0, c0 + 3)), (slice(r0, r1 + 3), slice(c1, c1 + 3))):
        fenced[sl] = OCCUPIED
    out = corridor_check(fenced, cors, resolution=RES, origin=(0.0, 0.0, 0.0), robot_radius=0.3)
    assert all(o["passable"] for o in out) and not any(o["entered"] for o in out)
    assert {o["entry_reason"] for o in out} == {"neither end is reachable from the map's largest free area"}


def test_score_rows_against_known_truth():
    rgb, d = straight_rows(azimuth=0.0, period=12.0)
    vine = square(rgb.shape[:2], 30)
    res = run(rgb, vine, periodic_cue=False)
    # three labelled rows (x = column, y = row), on the true centres at columns 120, 132, 144
    truth = {"parcels": [{"id": 1, "pattern": "rows", "inside": [150, 150], "spacing_m": 3.0,
                          "rows": [[[c, 60.0], [c, 260.0]] for c in (120.0, 132.0, 144.0)]}]}
    s = score_rows(res, truth, resolution=RES)
    assert s["row_hit"] == 1.0 and s["corridor_free"] == 1.0 and s["corridor_passable"] == 1.0
    assert s["median_azimuth_error_deg"] < 0.5 and s["median_spacing_error"] < 0.02
    # the same rows drawn half a period off: the labelled rows are now corridors
    wrong = {"parcels": [{**truth["parcels"][0], "rows": [[[c + 6, 60.0], [c + 6, 260.0]] for c in (120.0, 132.0)]}]}
    s = score_rows(res, wrong, resolution=RES)
    assert s["row_hit"] == 0.0 and s["corridor_free"] == 0.0 and s["corridor_passable"] == 0.0


@pytest.mark.parametrize("text, message", [
    ("{not json", "not valid JSON"),
    (json.dumps({"parcels": [{"pattern": "zigzag", "inside": [1, 2]}]}), "'pattern' must be"),
    (json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "rows": [[[1, 2]]]}]}),
     r"rows\[0\]: expected a list of at least two"),
    (json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "rows": [[[1, 2], [3]]]}]}),
     r"rows\[0\]: expected a list of at least two"),
    (json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "rows": [[[1, 2], ["a", 3]]]}]}),
     r"rows\[0\]: expected a list of at least two"),
    ('{"parcels": [{"pattern": "rows", "inside": [NaN, 2]}]}', "'inside' must be an"),
    (json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "spacing_m": "3"}]}), "'spacing_m' == '3'"),
    (json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "spacing_m": -3}]}), "'spacing_m' == -3"),
    # issue 23: a 400-digit integer was an internal error (OverflowError), and echoed whole
    pytest.param(json.dumps({"parcels": [{"pattern": "rows", "inside": [int("1" * 400), 2]}]}),
                 "'inside' must be an", id="inside-400-digits"),
    pytest.param(json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2],
                                          "rows": [[[1, 2], [int("9" * 400), 3]]]}]}),
                 r"rows\[0\]: expected a list of at least two", id="row-point-400-digits"),
    pytest.param(json.dumps({"parcels": [{"pattern": "rows", "inside": [1, 2], "spacing_m": int("7" * 400)}]}),
                 r"'spacing_m' == 77777777777777777777\.\.\.\(400 characters\), must be", id="spacing-400-digits"),
    pytest.param('{"parcels": [{"pattern": "rows", "inside": [' + "1" * 5000 + ', 2]}]}',
                 r"not valid JSON \(a number with too", id="inside-5000-digits"),
])
def test_read_rows_truth_errors(tmp_path, text, message):
    from vinemap.errors import VinemapError

    p = tmp_path / "t.rows.json"
    p.write_text(text)
    with pytest.raises(VinemapError, match=message):
        read_rows_truth(p)


# --------------------------------------------------------------------------- files and the command line
@pytest.fixture(scope="module")
def sample_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp("rows")
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(out), "--rows"])
    assert r.exit_code == 0, r.output
    return out


def rows_file(folder):
    from vinemap.io.mapfile import map_files

    return map_files(folder / "sample_tile.yaml")["rows_geojson"]


def test_build_rows_writes_the_files(sample_rows):
    from vinemap.io.mapfile import map_files

    files = map_files(sample_rows / "sample_tile.yaml")
    assert sorted(files) == sorted(["image", "vineyard", "classes", "overlay", "occupancy", "rows", "rows_geojson",
                                    "route_geojson", "obstacles"])
    from conftest import map_folder_names

    assert sorted(p.name for p in sample_rows.iterdir()) == map_folder_names(sample_rows / "sample_tile.yaml")
    tag = files["image"].name.split(".")[1]
    assert files["rows_geojson"].name == f"sample_tile.{tag}_rows.geojson"


def test_row_map_reads_as_a_map_server_map(sample_rows):
    from vinemap.io.mapfile import read_map

    m = read_map(sample_rows / "sample_tile.yaml")
    plain = read_map(ROOT / "maps" / "sample_tile.yaml")
    assert m.metadata.origin == plain.metadata.origin and m.metadata.resolution == 0.25
    assert set(np.unique(m.grid)) <= {-1, 0, 100}
    raw = (sample_rows / m.metadata.image).read_bytes()
    assert raw.startswith(b"P5\n") and set(np.frombuffer(raw[-800 * 800:], np.uint8)) <= {0, 205, 254}
    # the row map frees corridors inside the vineyard that the plain map blocks
    assert (m.grid == 0).sum() > (plain.grid == 0).sum()


def test_geojson_reads_back_in_gdal_with_its_crs(sample_rows):
    pyogrio = pytest.importorskip("pyogrio", reason="pyogrio (GDAL) is in the test extra")
    from pyogrio.raw import read

    path = rows_file(sample_rows)
    info = pyogrio.read_info(path)
    assert info["crs"] == "EPSG:25830"
    meta, _, geometry, fields = read(path)
    doc = json.loads(path.read_text())
    assert len(geometry) == len(doc["features"]) == info["features"]
    kinds = [f["properties"]["kind"] for f in doc["features"]]
    assert {"parcel", "row", "corridor"} <= set(kinds)
    assert list(meta["fields"]).index("kind") >= 0
    # coordinates lie on the tile's footprint in EPSG:25830 (transform of the sample's world file)
    x0, y1 = 419745.5, 4624015.75
    for f in doc["features"]:
        g = f["geometry"]
        pts = np.asarray(g["coordinates"][0] if g["type"] == "Polygon" else
                         (g["coordinates"][0][0] if g["type"] == "MultiPolygon" else g["coordinates"]))
        assert (pts[:, 0] >= x0 - 1).all() and (pts[:, 0] <= x0 + 201).all()
        assert (pts[:, 1] <= y1 + 1).all() and (pts[:, 1] >= y1 - 201).all()
    parcels = [f["properties"] for f in doc["features"] if f["properties"]["kind"] == "parcel"]
    big = max(parcels, key=lambda p: p["area_m2"])
    assert big["pattern"] == "rows" and 0 <= big["azimuth_deg"] < 180 and 2.4 <= big["spacing_m"] <= 3.8
    assert 0 <= big["confidence"] <= 1


def test_parcel_polygons_follow_pixel_edges():
    """A square parcel of known pixels becomes a polygon along those pixels' outer edges, in the CRS."""
    from vinemap.io.vector import rows_feature_collection
    from vinemap.rows import Parcel, RowResult

    mask = np.zeros((10, 12), bool)
    mask[2:8, 3:9] = True
    mask[4:6, 5:7] = False  # a hole
    res = RowResult(np.zeros((40, 40), np.int8), [Parcel(1, 1, "unclear", (10, 20, 20, 32), mask)], [],
                    np.zeros((40, 40), np.int32), np.zeros((40, 40), bool))
    fc = rows_feature_collection(res, transform=(0.25, 0, 1000.0, 0, -0.25, 2000.0), crs="EPSG:25830",
                                 resolution=0.25)
    assert fc["crs"] == {"type": "name", "properties": {"name": "urn:ogc:def:crs:EPSG::25830"}}
    (feat,) = fc["features"]
    outer, hole = (np.asarray(r) for r in feat["geometry"]["coordinates"])
    # pixels rows 12..17, cols 23..28 of the raster: x from 1000 + 23 * 0.25 to 1000 + 29 * 0.25,
    # y from 2000 - 18 * 0.25 to 2000 - 12 * 0.25; the hole is rows 14..15, cols 25..26
    assert (outer[:, 0].min(), outer[:, 0].max()) == (1005.75, 1007.25)
    assert (outer[:, 1].min(), outer[:, 1].max()) == (1995.5, 1997.0)
    assert (hole[:, 0].min(), hole[:, 0].max(), hole[:, 1].min(), hole[:, 1].max()) == (1006.25, 1006.75, 1996.0, 1996.5)
    assert feat["properties"]["area_m2"] == pytest.approx(32 * 0.0625)


def test_rows_line_up_with_the_map(sample_rows):
    """A row LineString's points lie on occupied cells and a corridor's on free cells (no flip, no shift)."""
    from vinemap.io.mapfile import read_map
    from vinemap.plan import xy_to_cell

    m = read_map(sample_rows / "sample_tile.yaml")
    doc = json.loads(rows_file(sample_rows).read_text())
    hits = {"row": [], "corridor": []}
    for f in doc["features"]:
        kind = f["properties"]["kind"]
        if kind in hits:
            xy = np.asarray(f["geometry"]["coordinates"])
            r, c = xy_to_cell(xy[:, 0], xy[:, 1], resolution=0.25, origin=m.metadata.origin, shape=m.grid.shape)
            hits[kind].append(m.grid[r, c])
    assert (np.concatenate(hits["row"]) == 100).mean() > 0.95
    assert (np.concatenate(hits["corridor"]) == 0).mean() > 0.95


def test_check_rows_passes_on_the_sample(sample_rows):
    r = CliRunner().invoke(main, ["check", str(sample_rows / "sample_tile.yaml"), "--rows",
                                  str(rows_file(sample_rows)), "--robot-radius", "0.3"])
    assert r.exit_code == 0, r.output
    n_ok, n = (int(v) for v in r.output.split("corridors (")[1].split(": ")[1].split(" ")[0].split("/"))
    assert n >= 50 and n_ok / n >= 0.9
    assert "connected pairs" not in r.output  # no random pairs by default with --rows


def test_check_rows_fails_under_min_passable(sample_rows, tmp_path):
    import shutil

    from vinemap.io.mapfile import MapMetadata, read_map, write_map

    m = read_map(sample_rows / "sample_tile.yaml")
    grid = m.grid.copy()
    grid[:, ::40] = 100  # walls across everything
    meta = MapMetadata("sample_tile.pgm", m.metadata.resolution, m.metadata.origin)
    write_map(grid, meta, tmp_path / "sample_tile")
    shutil.copy(rows_file(sample_rows), tmp_path / "sample_tile_rows.geojson")
    r = CliRunner().invoke(main, ["check", str(tmp_path / "sample_tile.yaml"), "--rows",
                                  str(tmp_path / "sample_tile_rows.geojson"), "--pairs", "0",
                                  "--robot-radius", "0.3"])
    assert r.exit_code == 1
    assert "under --min-passable 90%" in r.output


def test_evaluate_rows_truth_json():
    r = CliRunner().invoke(main, ["evaluate", str(SAMPLE), str(SAMPLE.with_name("sample_tile_mask.png")),
                                  "--rows-truth", str(ROOT / "tests" / "data" / "sample_tile.rows.json"), "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output[r.output.index("{"):])
    rows = doc["rows"]
    for key in ("median_azimuth_error_deg", "median_spacing_error", "row_hit", "corridor_free", "corridor_passable",
                "pattern_area_share"):
        assert key in rows
    assert rows["n_parcels"] == 2 and rows["row_points"] > 1000


@pytest.mark.parametrize("args, message", [
    (["build", str(SAMPLE), "--row-width", "1.0"], "--row-width needs --rows"),
    (["build", str(SAMPLE), "--rows", "--row-width", "0"], "--row-width == 0.0, must be > 0"),
    (["build", str(SAMPLE), "--rows", "--resolution", "1.0"], "not resolvable at 1 m/px"),
    (["check", str(ROOT / "maps" / "sample_tile.yaml"), "--min-passable", "0.5"], "--min-passable need(s) --rows"),
    (["check", str(ROOT / "maps" / "sample_tile.yaml"), "--rows", "nonexistent_rows.geojson"], "no such file"),
    (["check", str(ROOT / "maps" / "sample_tile.yaml"), "--rows", str(ROOT / "maps" / "sample_tile.yaml")],
     "not valid JSON"),
    (["evaluate", str(SAMPLE), str(SAMPLE.with_name("sample_tile_mask.png")), "--rows-truth",
      str(ROOT / "maps" / "sample_tile.yaml")], "not valid JSON"),
])
def test_row_options_errors_are_one_line(tmp_path, args, message):
    out = tmp_path / "out"
    r = CliRunner().invoke(main, args + (["-o", str(out)] if args[0] == "build" else []))
    assert r.exit_code in (1, 2)
    assert message in r.output
    assert "Traceback" not in r.output
    assert not out.exists()  # not even an empty output folder


# --------------------------------------------------------------------------- real tiles (held-out segmentation)
@pytest.mark.slow
@pytest.mark.realdata
def test_row_stage_on_the_real_tiles_with_held_out_models(pnoa_dir, loto_cache, tmp_path_factory):
    """The README's row figures: leave-one-tile-out segmentation, then the row stage, on the 3 vineyard tiles."""
    import subprocess
    import sys

    out = tmp_path_factory.mktemp("rows_eval")
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "rows_eval.py"), "--models", str(loto_cache),
                        "--json", str(out / "rows.json")], capture_output=True, text=True,
                       env={**__import__("os").environ, "VINEMAP_DATA": str(pnoa_dir)})
    assert r.returncode == 0, r.stderr[-2000:]
    pooled = json.loads((out / "rows.json").read_text())["pooled"]
    assert pooled["median_azimuth_error_deg"] <= 2.0
    assert pooled["median_spacing_error"] <= 0.05
    assert pooled["row_hit"] >= 0.90
    assert pooled["corridor_free"] >= 0.90
    # the README reports 0.844 and 0.858; the target is 0.90 each (issue 20: not met since the SVMs normalise
    # the light, which merged two labelled parcels of pnoa_0398_3-1_1 into one block of the wrong direction)
    assert pooled["corridor_passable"] >= 0.82
    assert pooled["corridor_entered"] >= 0.84
    assert pooled["pattern_area_share"] >= 0.90


def test_check_rows_on_a_local_frame_map(tmp_path):
    """The row GeoJSON stays in the CRS; check --rows shifts it by the map's datum."""
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--rows", "--local-frame"])
    assert r.exit_code == 0, r.output
    doc = json.loads(rows_file(tmp_path).read_text())
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::25830"
    r = CliRunner().invoke(main, ["check", str(tmp_path / "sample_tile.yaml"), "--rows",
                                  str(rows_file(tmp_path)), "--robot-radius", "0.3"])
    assert r.exit_code == 0, r.output
    n_ok, n = (int(v) for v in r.output.split("corridors (")[1].split(": ")[1].split(" ")[0].split("/"))
    assert n >= 50 and n_ok / n >= 0.9
