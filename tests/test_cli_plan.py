"""Tests of ``vinemap plan`` and ``vinemap check`` (vinemap._cli_plan) and vinemap.testing."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from vinemap._cli_plan import PATH_COLOURS
from vinemap.cli import main
from vinemap.errors import NavigabilityError
from vinemap.io.mapfile import MapMetadata, write_map
from vinemap.render import INFLATED_COLOUR
from vinemap.testing import assert_navigable

O = 100
RES, OX, OY = 0.1, 100.0, 200.0


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def rooms(gap=True) -> np.ndarray:
    """30 x 40 cells, a wall at column 20 with a door in rows 10..13 (or none)."""
    g = np.zeros((30, 40), np.int8)
    g[:, 20] = O
    if gap:
        g[10:14, 20] = 0
    g[:3, :3] = -1
    return g


@pytest.fixture
def map_yaml(tmp_path):
    yaml_path, _ = write_map(rooms(), MapMetadata("x.pgm", RES, (OX, OY, 0.0)), tmp_path / "sample")
    return yaml_path


@pytest.fixture
def walled_yaml(tmp_path):
    yaml_path, _ = write_map(rooms(gap=False), MapMetadata("x.pgm", RES, (OX, OY, 0.0)), tmp_path / "walled")
    return yaml_path


def read_csv(path):
    lines = path.read_text().splitlines()
    assert lines[0] == "x,y"
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]])


# --------------------------------------------------------------------------- plan
def test_plan_found_prints_and_writes_csv(map_yaml, tmp_path):
    out = tmp_path / "path.csv"
    result = run("plan", map_yaml, "--start", 100.52, 200.55, "--goal", 103.51, 202.52, "-o", out)
    assert result.exit_code == 0, result.output
    assert result.output.startswith("astar: length ")
    assert " m, time " in result.output and " states, " in result.output
    assert str(out) in result.output
    xy = read_csv(out)
    np.testing.assert_allclose(xy[0], (100.55, 200.55))  # snapped to the cell centre
    np.testing.assert_allclose(xy[-1], (103.55, 202.55))
    steps = np.hypot(*np.diff(xy, axis=0).T)
    length = float(result.output.split("length ")[1].split(" m")[0])
    assert steps.sum() == pytest.approx(length, abs=1e-3)
    assert ((xy[:, 0] > 102.0) & (xy[:, 0] < 102.1)).any()  # crossed the wall column
    crossing = xy[(xy[:, 0] > 102.0) & (xy[:, 0] < 102.1)]
    assert ((crossing[:, 1] > 201.6) & (crossing[:, 1] < 202.0)).all()  # through the door


def test_plan_both_planners_and_overlay(map_yaml, tmp_path):
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    args = ("plan", map_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "--planner", "both",
            "--seed", 3, "-o", out, "--overlay", png)
    result = run(*args)
    assert result.exit_code == 0, result.output
    assert "astar: length" in result.output and "rrtconnect: length" in result.output
    for name in ("astar", "rrtconnect"):
        xy = read_csv(tmp_path / f"p_{name}.csv")
        np.testing.assert_allclose(xy[[0, -1]], [(100.55, 200.55), (103.55, 202.55)])
    first = png.read_bytes()
    image = cv2.imdecode(np.frombuffer(first, np.uint8), cv2.IMREAD_COLOR)[:, :, ::-1]
    # 30 x 40 cells enlarged 8x (at most 8x, towards 512 px), then a legend band below
    assert image.shape[1] == 320 and image.shape[0] > 240
    band = image[240:]
    assert (band == 255).all(axis=2).mean() > 0.8  # white, with a swatch of each colour
    for colour in [(0, 0, 0), (205, 205, 205), INFLATED_COLOUR, PATH_COLOURS["astar"], PATH_COLOURS["rrtconnect"]]:
        assert (band == colour).all(axis=2).any(), colour
    result = run(*args, "--overwrite")
    assert result.exit_code == 0, result.output
    assert png.read_bytes() == first  # deterministic


def test_plan_both_writes_the_astar_path_when_rrtconnect_fails(map_yaml, tmp_path, monkeypatch):
    """Issue 23: with --planner both, an RRTConnect failure wrote nothing although A* had found a path. The A*
    path (CSV and overlay) is written, and the failure is the one-line error (exit 1)."""
    import vinemap._cli_plan as cli_plan
    from vinemap.errors import NoPathError

    real = cli_plan.plan_path

    def rrt_fails(*a, planner, **k):
        if planner == "rrtconnect":
            raise NoPathError("no solution within the 1 s time budget")
        return real(*a, planner=planner, **k)

    monkeypatch.setattr(cli_plan, "plan_path", rrt_fails)
    out, png = tmp_path / "p.csv", tmp_path / "p.png"
    r = run("plan", map_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "--planner", "both", "-o", out,
            "--overlay", png)
    assert r.exit_code == 1, r.output
    assert "astar: length" in r.output and str(tmp_path / "p_astar.csv") in r.output
    err = [ln for ln in r.output.splitlines() if ln.startswith("Error:")]
    assert err == ["Error: rrtconnect: no solution within the 1 s time budget (the astar path is written)"]
    assert (tmp_path / "p_astar.csv").is_file() and png.is_file()
    assert not (tmp_path / "p_rrtconnect.csv").exists()
    np.testing.assert_allclose(read_csv(tmp_path / "p_astar.csv")[[0, -1]], [(100.55, 200.55), (103.55, 202.55)])


def test_plan_overlay_on_source_image(tmp_path):
    photo = np.zeros((60, 80, 3), np.uint8)
    photo[..., 1] = 120
    ok, buf = cv2.imencode(".png", photo)
    (tmp_path / "tile.png").write_bytes(buf.tobytes())
    meta = MapMetadata("x.pgm", RES, (OX, OY, 0.0), extras={"source_image": "tile.png"})
    yaml_path, _ = write_map(rooms(), meta, tmp_path / "m")
    pic = tmp_path / "on_photo.png"
    result = run("plan", yaml_path, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "--overlay-image", pic)
    assert result.exit_code == 0, result.output
    drawn = cv2.imdecode(np.frombuffer(pic.read_bytes(), np.uint8), cv2.IMREAD_COLOR)
    assert drawn.shape[1] == 80 and drawn.shape[0] > 60  # the tile, then the legend band
    drawn = drawn[:60]
    assert (drawn != photo).any(axis=2).sum() > 50  # the path and markers were drawn
    # the wall (cell column 20 = pixel columns 40-41; below the door, cell rows 14-29 = pixel rows 28-59)
    # and the unknown corner (cells 0-2) are tinted as no-go, the rooms' far corners are not
    changed = (drawn != photo).any(axis=2)
    assert changed[28:, 40:42].all() and changed[:6, :6].all() and not changed[50:, 70:].any()
    assert not changed[28:, 36:40].any()  # radius 0: the wall is not grown


def test_plan_overlay_shows_the_inflated_obstacles(map_yaml, tmp_path):
    """Cells free in the map but within the robot radius of an obstacle are drawn pink, and only those."""
    from vinemap.plan import free_space

    png = tmp_path / "p.png"
    r = run("plan", map_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "--robot-radius", 0.1,
            "--overlay", png)
    assert r.exit_code == 0, r.output
    cells = cv2.imread(str(png))[:240, :, ::-1][4::8, 4::8]  # the centre pixel of each cell (8x)
    grid = rooms()
    expected = (grid == 0) & ~free_space(grid, robot_radius=0.1, resolution=RES)
    assert expected.sum() > 50  # both sides of the wall and round the unknown corner
    undrawn = np.isin(cells.reshape(-1, 3).view([("", np.uint8)] * 3).ravel(),
                      np.array([(0, 0, 0), (254, 254, 254), (205, 205, 205), INFLATED_COLOUR], np.uint8)
                      .view([("", np.uint8)] * 3).ravel()).reshape(grid.shape)
    assert undrawn.mean() > 0.9  # the path and markers cover the rest
    pink = (cells == INFLATED_COLOUR).all(axis=2)
    np.testing.assert_array_equal(pink[undrawn], expected[undrawn])

def test_plan_overlay_image_without_source_image(map_yaml, tmp_path):
    result = run("plan", map_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5,
                 "--overlay-image", tmp_path / "x.png")
    assert result.exit_code == 1
    assert "names no source_image" in result.output
    assert not (tmp_path / "x.png").exists()


def test_plan_pixels(map_yaml, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert run("plan", map_yaml, "--start", 5, 24, "--goal", 35, 5, "--pixels", "-o", a).exit_code == 0
    assert run("plan", map_yaml, "--start", 100.55, 200.55, "--goal", 103.55, 202.45, "-o", b).exit_code == 0
    assert a.read_text() == b.read_text()


@pytest.mark.parametrize("start, goal, extra, message", [
    ((102.05, 201.05), (103.5, 202.5), (), "is inside an obstacle"),
    ((100.05, 202.95), (103.5, 202.5), (), "is in unknown space"),
    ((100.5, 200.5), (104.5, 202.5), (), "goal (104.5, 202.5) m is outside the map"),
    ((101.95, 201.05), (103.5, 202.5), ("--robot-radius", 0.1), "inflated by the robot radius 0.1 m"),
])
def test_plan_no_path_exit_1(map_yaml, start, goal, extra, message):
    result = run("plan", map_yaml, "--start", *start, "--goal", *goal, *extra)
    assert result.exit_code == 1, result.output
    assert message in result.output
    assert result.output.startswith("Error: ")


@pytest.mark.parametrize("planner", ["astar", "rrtconnect", "both"])
def test_plan_unreachable_exit_1(walled_yaml, tmp_path, planner):
    out = tmp_path / "p.csv"
    result = run("plan", walled_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "--planner", planner,
                 "--time", 0.1, "-o", out)
    assert result.exit_code == 1, result.output
    assert "not reachable" in result.output
    assert not list(tmp_path.glob("p*.csv"))


@pytest.mark.parametrize("args, option", [
    (("--start", "nan", 1, "--goal", 1, 1), "--start"),
    (("--start", 1, 1, "--goal", 1, "inf"), "--goal"),
    (("--start", 1, 1, "--goal", 1, 1, "--robot-radius", -0.5), "--robot-radius"),
    (("--start", 1, 1, "--goal", 1, 1, "--time", 0), "--time"),
    (("--start", 1, 1, "--goal", 1, 1, "--planner", "dijkstra"), "--planner"),
    (("--start", 1, 1, "--goal", 1, 1, "--unknown", "maybe"), "--unknown"),
    (("--goal", 1, 1), "--start"),
])
def test_plan_bad_usage_exit_2(map_yaml, args, option):
    result = run("plan", map_yaml, *args)
    assert result.exit_code == 2, result.output
    assert option in result.output


def test_plan_negative_coordinates_parse(map_yaml):
    result = run("plan", map_yaml, "--start", -1.5, 200.5, "--goal", 103.5, 202.5)
    assert result.exit_code == 1 and "outside the map" in result.output


def test_plan_refuses_to_overwrite(map_yaml, tmp_path):
    out = tmp_path / "p.csv"
    out.write_text("keep")
    args = ("plan", map_yaml, "--start", 100.5, 200.5, "--goal", 103.5, 202.5, "-o", out)
    result = run(*args)
    assert result.exit_code == 1 and "--overwrite" in result.output
    assert out.read_text() == "keep"
    assert run(*args, "--overwrite").exit_code == 0
    assert out.read_text().startswith("x,y\n")


def test_plan_missing_map_exit_1(tmp_path):
    result = run("plan", tmp_path / "nope.yaml", "--start", 0, 0, "--goal", 1, 1)
    assert result.exit_code == 1 and "not found" in result.output


def test_plan_on_hand_written_pgm_map(tmp_path):
    # 3 x 4 map_saver-style PGM: top row occupied except the last column
    pixels = np.full((3, 4), 254, np.uint8)
    pixels[0, :3] = 0
    (tmp_path / "hand.pgm").write_bytes(b"P5\n4 3\n255\n" + pixels.tobytes())
    (tmp_path / "hand.yaml").write_text("image: hand.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\n"
                                        "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    out = tmp_path / "p.csv"
    result = run("plan", tmp_path / "hand.yaml", "--start", 1.25, 2.25, "--goal", 2.75, 3.25, "-o", out)
    assert result.exit_code == 0, result.output
    # rows bottom to top: (2, 0) -> (1, 1) -> (1, 2) -> (1, 3) -> (0, 3); the optimal paths tie and
    # the deterministic tie-break (nearer the goal first) takes the diagonal first
    np.testing.assert_allclose(read_csv(out), [(1.25, 2.25), (1.75, 2.75), (2.25, 2.75), (2.75, 2.75),
                                               (2.75, 3.25)])
    assert "length 2.207 m" in result.output  # 3 straight half-metre steps + one diagonal


def test_plan_help_has_examples():
    result = run("plan", "--help")
    assert result.exit_code == 0
    assert "$ vinemap plan maps/sample.yaml --start" in result.output
    assert "--overlay-image" in result.output and "--pixels" in result.output


# --------------------------------------------------------------------------- check
def test_check_ok(map_yaml):
    result = run("check", map_yaml, "--pairs", 3, "--seed", 1)
    assert result.exit_code == 0, result.output
    assert "connected pairs (largest component): 3/3 ok" in result.output
    assert result.output.rstrip().endswith("result: OK")
    again = run("check", map_yaml, "--pairs", 3, "--seed", 1)
    strip = lambda text: [line.split(";")[0] for line in text.splitlines()]  # noqa: E731 - timings vary
    assert strip(again.output) == strip(result.output)


def test_check_two_components(walled_yaml):
    result = run("check", walled_yaml, "--pairs", 2, "--time", 0.5)
    assert result.exit_code == 0, result.output
    assert "2 component(s)" in result.output
    assert "disconnected pairs (different components): 2/2 ok" in result.output


def test_check_failure_exit_1(tmp_path):
    yaml_path, _ = write_map(np.full((6, 6), O, np.int8), MapMetadata("x.pgm", RES, (OX, OY, 0.0)),
                             tmp_path / "blocked")
    result = run("check", yaml_path)
    assert result.exit_code == 1
    assert "result: FAILED" in result.output
    last = result.output.strip().splitlines()[-1]
    assert last.startswith("Error: ") and "not navigable: no free cell" in last


@pytest.mark.parametrize("args, option", [
    (("--pairs", -1), "--pairs"),
    (("--robot-radius", "nan"), "--robot-radius"),
    (("--length-factor", 0.5), "--length-factor"),
    (("--planner", "astar"), "--planner"),
])
def test_check_bad_usage_exit_2(map_yaml, args, option):
    result = run("check", map_yaml, *args)
    assert result.exit_code == 2, result.output
    assert option in result.output


def test_check_help_has_examples():
    result = run("check", "--help")
    assert result.exit_code == 0 and "$ vinemap check maps/sample.yaml" in result.output


# --------------------------------------------------------------------------- vinemap.testing
def test_assert_navigable(map_yaml, tmp_path):
    report = assert_navigable(map_yaml, pairs=2)
    assert report.ok
    yaml_path, _ = write_map(np.full((6, 6), O, np.int8), MapMetadata("x.pgm", RES, (OX, OY, 0.0)),
                             tmp_path / "blocked")
    with pytest.raises(NavigabilityError, match="(?s)is not navigable:.*no free cell"):
        assert_navigable(yaml_path)
    with pytest.raises(AssertionError):
        assert_navigable(yaml_path)


def test_map_coordinates_print_to_the_millimetre(tmp_path):
    """UTM northings keep every digit in messages (not 4.62357e+06)."""
    from vinemap.io.mapfile import MapMetadata, write_map

    grid = np.zeros((8, 8), np.int8)
    write_map(grid, MapMetadata("m.pgm", 0.25, (419600.0, 4623570.25, 0.0)), tmp_path / "m")
    r = CliRunner().invoke(main, ["plan", str(tmp_path / "m.yaml"), "--start", "419600.5", "4623571.125",
                                  "--goal", "419700", "4623600"])
    assert r.exit_code == 1
    assert "goal (419700, 4623600) m is outside the map (x 419600..419602 m, y 4623570.25..4623572.25 m)" in r.output


@pytest.mark.parametrize("cmd", ["plan", "check"])
def test_time_budget_over_a_day_is_a_usage_error(cmd):
    """OMPL's deadline overflows for budgets near 1e10 s and a reachable goal then 'times out' at once."""
    from conftest import ROOT

    args = [cmd, str(ROOT / "maps" / "sample_tile.yaml"), "--time", "1e10"]
    if cmd == "plan":
        args += ["--pixels", "--start", "60", "380", "--goal", "760", "760", "--planner", "rrtconnect"]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 2
    assert "--time == 10000000000.0, must be <= 86400" in r.output


def test_ompl_time_limit_bound():
    from vinemap.errors import UsageError
    from vinemap.plan import MAX_TIME_S, ompl_path

    free = np.ones((20, 20), bool)
    path, stats = ompl_path(free, (1, 1), (18, 18), time_limit=MAX_TIME_S, cost_threshold=1e9, seed=1)
    assert stats.status == "Exact solution" and stats.time_s < 60  # a day's budget still plans at once
    with pytest.raises(UsageError, match="time_limit == 1e\\+10 s, must be <= 86400 s"):
        ompl_path(free, (1, 1), (18, 18), time_limit=1e10)


def test_ompl_does_not_spend_its_budget_on_an_unreachable_goal(tmp_path):
    import time

    grid = np.zeros((40, 40), np.int8)
    grid[:, 20] = 100  # a wall: the two halves are separate components
    write_map(grid, MapMetadata("w.pgm", 0.25, (0.0, 0.0, 0.0)), tmp_path / "w")
    t0 = time.perf_counter()
    r = CliRunner().invoke(main, ["plan", str(tmp_path / "w.yaml"), "--pixels", "--start", "5", "5",
                                  "--goal", "35", "35", "--planner", "rrtstar", "--time", "30"])
    assert time.perf_counter() - t0 < 10
    assert r.exit_code == 1
    assert "rrtstar: goal pixel (35, 35) is not reachable from start pixel (5, 5): they lie in different " \
           "connected components of free space" in r.output


def test_info_and_check_give_the_size_the_same_way(tmp_path):
    grid = np.zeros((4, 10), np.int8)  # 4 rows, 10 columns
    write_map(grid, MapMetadata("s.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "s")
    info = CliRunner().invoke(main, ["info", str(tmp_path / "s.yaml")])
    check = CliRunner().invoke(main, ["check", str(tmp_path / "s.yaml"), "--pairs", "1"])
    assert "10 x 4 cells (width x height)" in info.output
    assert "map: 10 x 4 cells (width x height)" in check.output


def test_lonlat_on_a_projected_map_is_named():
    from conftest import ROOT

    r = CliRunner().invoke(main, ["plan", str(ROOT / "maps" / "sample_tile.yaml"), "--start", "-3.7", "41.6",
                                  "--goal", "419800", "4623900"])
    assert r.exit_code == 1
    assert ("--start (-3.7, 41.6) looks like longitude/latitude in degrees, but the map is in EPSG:25830 "
            "(x 419745.5..419945.5 m, y 4623815.75..4624015.75 m)") in r.output
    assert "gdaltransform -s_srs EPSG:4326 -t_srs EPSG:25830" in r.output


def test_rotated_map_is_a_one_line_map_error(tmp_path):
    grid = np.zeros((6, 6), np.int8)
    write_map(grid, MapMetadata("r.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "r")
    y = tmp_path / "r.yaml"
    y.write_text(y.read_text().replace("origin: [0.0, 0.0, 0.0]", "origin: [0.0, 0.0, 0.5]"))
    for cmd in (["plan", str(y), "--start", "1", "1", "--goal", "2", "2"], ["check", str(y)]):
        r = CliRunner().invoke(main, cmd)
        assert r.exit_code == 1
        assert "origin yaw == 0.5: vinemap plans on north-up maps only" in r.output
        assert "Usage:" not in r.output


def test_usage_errors_show_the_subcommands_usage(tmp_path):
    """A vinemap UsageError raised inside a command shows that command's usage line, not the group's."""
    from conftest import SAMPLE

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--map-resolution", "0.3"])
    assert r.exit_code == 2
    assert "--map-resolution == 0.3, must be a whole multiple" in r.output
    assert "build [OPTIONS] TILE" in r.output
    assert "COMMAND [ARGS]" not in r.output


@pytest.mark.parametrize("which", ["yaml", "pgm"])
def test_outputs_that_are_inputs_are_refused(tmp_path, which):
    grid = np.zeros((8, 8), np.int8)
    yaml_path, pgm_path = write_map(grid, MapMetadata("i.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "i")
    target = {"yaml": yaml_path, "pgm": pgm_path}[which]
    before = target.read_bytes()
    r = CliRunner().invoke(main, ["plan", str(tmp_path / "i.yaml"), "--pixels", "--start", "1", "1", "--goal", "6",
                                  "6", "--overlay", str(target), "--overwrite"])
    assert r.exit_code == 2
    assert "this command reads; write the output elsewhere" in r.output
    assert target.read_bytes() == before


@pytest.mark.parametrize("which", ["rows", "tagged_rows", "sidecar", "lock", "pending"])
def test_outputs_that_are_the_maps_own_files_are_refused(tmp_path, which):
    """Issue 23: `plan --overwrite -o` replaced the map's rows file (named under the YAML's files:) or the
    folder's lock file. Every file of the map's generation and vinemap's bookkeeping files are refused."""
    grid = np.zeros((8, 8), np.int8)
    (tmp_path / "rows.geojson").write_text('{"type": "FeatureCollection", "features": []}')
    meta = MapMetadata("i.pgm", 0.5, (0.0, 0.0, 0.0), extras={"files": {"rows_geojson": "rows.geojson"}})
    yaml_path, pgm_path = write_map(grid, meta, tmp_path / "i")
    stem = pgm_path.name[:-len(".pgm")]
    (tmp_path / f"{stem}_rows.geojson").write_text("{}")
    target = {"rows": tmp_path / "rows.geojson", "tagged_rows": tmp_path / f"{stem}_rows.geojson",
              "sidecar": tmp_path / f"{stem}.wld", "lock": tmp_path / ".vinemap.lock",
              "pending": tmp_path / ".i.vinemap-pending"}[which]
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    r = CliRunner().invoke(main, ["plan", str(yaml_path), "--pixels", "--start", "1", "1", "--goal", "6", "6",
                                  "-o", str(target), "--overwrite"])
    assert r.exit_code == 2, r.output
    assert "write the output elsewhere" in r.output and "Traceback" not in r.output
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def _two_rooms(tmp_path):
    """Two free rooms split by a wall; 0.5 m cells, origin (0, 0): room A x < 5 m, room B x > 5.5 m."""
    grid = np.zeros((20, 22), np.int8)
    grid[:, 10] = 100
    write_map(grid, MapMetadata("rooms.pgm", 0.5, (0.0, 0.0, 0.0)), tmp_path / "rooms")
    return tmp_path / "rooms.yaml"


def test_check_waypoints_must_be_free_and_mutually_reachable(tmp_path):
    y = _two_rooms(tmp_path)
    ok = tmp_path / "ok.csv"
    ok.write_text("x,y\n1.25,1.25\n4.25,8.75\n")
    r = CliRunner().invoke(main, ["check", str(y), "--pairs", "0", "--waypoints", str(ok)])
    assert r.exit_code == 0, r.output
    assert "waypoints" in r.output and "2/2 free and reachable" in r.output
    bad = tmp_path / "bad.csv"
    bad.write_text("1.25 1.25\n8.25 1.25\n5.25 3.0\n99 99\n")
    r = CliRunner().invoke(main, ["check", str(y), "--pairs", "0", "--waypoints", str(bad)])
    assert r.exit_code == 1
    assert "waypoint 2 (8.25, 1.25) m: not reachable from waypoint 1" in r.output
    assert "waypoint 3 (5.25, 3) m: blocked" in r.output
    assert "waypoint 4 (99, 99) m: outside the map" in r.output
    assert "3 of 4 waypoints are blocked or not reachable" in r.output


def test_check_min_largest_share_and_json(tmp_path):
    import json

    y = _two_rooms(tmp_path)
    r = CliRunner().invoke(main, ["check", str(y), "--pairs", "0", "--min-largest-share", "0.6", "--json"])
    assert r.exit_code == 1
    doc = json.loads(r.output[: r.output.rindex("}") + 1])
    assert doc["ok"] is False and doc["width"] == 22 and doc["height"] == 20
    assert doc["components"]["count"] == 2 and doc["components"]["largest_share"] == pytest.approx(11 / 21)
    assert "under --min-largest-share 60%" in doc["failures"][0]
    r = CliRunner().invoke(main, ["check", str(y), "--pairs", "0", "--min-largest-share", "0.5", "--json"])
    assert r.exit_code == 0 and json.loads(r.output)["ok"] is True


def test_check_bad_waypoints_file(tmp_path):
    y = _two_rooms(tmp_path)
    w = tmp_path / "w.csv"
    w.write_text("x,y\n1,2\nthree,4\n")
    r = CliRunner().invoke(main, ["check", str(y), "--waypoints", str(w)])
    assert r.exit_code == 2 and "line 3: expected 'x,y' in map-frame metres" in r.output


def test_plan_writes_geojson_in_the_maps_crs(tmp_path):
    import json

    from conftest import ROOT

    args = ["plan", str(ROOT / "maps" / "sample_tile.yaml"), "--start", "419760.625", "4623920.625", "--goal",
            "419935.625", "4623825.625"]
    r = CliRunner().invoke(main, args + ["-o", str(tmp_path / "p.geojson")])
    assert r.exit_code == 0, r.output
    CliRunner().invoke(main, args + ["-o", str(tmp_path / "p.csv")])
    doc = json.loads((tmp_path / "p.geojson").read_text())
    assert doc["crs"]["properties"]["name"] == "urn:ogc:def:crs:EPSG::25830"
    xy = np.asarray(doc["features"][0]["geometry"]["coordinates"])
    csv = np.loadtxt(tmp_path / "p.csv", delimiter=",", skiprows=1)
    assert np.allclose(xy, csv, atol=1e-6)
    assert xy[0].tolist() == pytest.approx([419760.625, 4623920.625])
    pyogrio = pytest.importorskip("pyogrio")
    assert pyogrio.read_info(tmp_path / "p.geojson")["crs"] == "EPSG:25830"


def test_source_image_is_relative_to_the_map_folder(tmp_path, monkeypatch):
    """Built from another working directory, then the map folder and its tile moved together: the overlay
    still finds the tile (source_image is stored relative to the map's folder, not to the cwd)."""
    import shutil

    import yaml

    from conftest import SAMPLE

    site = tmp_path / "site"
    (site / "tiles").mkdir(parents=True)
    shutil.copy(SAMPLE, site / "tiles" / "t.png")
    shutil.copy(SAMPLE.with_suffix(".pgw"), site / "tiles" / "t.pgw")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    r = run("build", "../site/tiles/t.png", "-o", "../site/maps", "--vineyard-only")
    assert r.exit_code == 0, r.output
    assert yaml.safe_load((site / "maps" / "t.yaml").read_text())["source_image"] == "../tiles/t.png"
    moved = tmp_path / "moved"
    shutil.move(site, moved)
    monkeypatch.chdir(tmp_path)
    r = run("plan", moved / "maps" / "t.yaml", "--pixels", "--start", "20", "780", "--goal", "780", "780",
            "--overlay-image", tmp_path / "o.png")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o.png").is_file()


@pytest.mark.parametrize("command", [["plan", "--pixels", "--start", "0", "0", "--goal", "3", "3"], ["check"],
                                     ["info"]])
def test_image_outside_the_folder_needs_allow_outside(tmp_path, command):
    """plan, check and info refuse a map image outside the YAML's folder, saying which option allows it."""
    yaml_path, pgm = write_map(np.zeros((4, 4), np.int8), MapMetadata("x.pgm", RES, (OX, OY, 0.0)),
                               tmp_path / "shared" / "m")
    (tmp_path / "maps").mkdir()
    moved = tmp_path / "maps" / "m.yaml"
    moved.write_text(yaml_path.read_text().replace(f"image: {pgm.name}", f"image: ../shared/{pgm.name}"))
    args = [command[0], str(moved)] + command[1:]
    r = CliRunner().invoke(main, args)
    assert r.exit_code == 1
    assert "resolves outside the map's folder" in r.output and "--allow-outside" in r.output
    assert len(r.output.strip().splitlines()) == 1
    r = CliRunner().invoke(main, args + ["--allow-outside"])
    assert r.exit_code == 0, r.output


def test_check_fails_a_map_with_one_free_cell_whatever_pairs(tmp_path):
    grid = np.full((20, 30), 100, np.int8)
    grid[10, 10] = 0
    yaml_path, _ = write_map(grid, MapMetadata("x.pgm", RES, (OX, OY, 0.0)), tmp_path / "one")
    for pairs in ("0", "10"):
        r = CliRunner().invoke(main, ["check", str(yaml_path), "--pairs", pairs])
        assert r.exit_code == 1, r.output
        assert "the largest free-space component has a single cell" in r.output


@pytest.mark.parametrize("what, message", [
    ("fifo", "not a regular file (a device, FIFO or socket), so not a waypoints file"),
    ("zero", "not a regular file"),
    ("big", "over the 1048576-byte limit for a waypoints file"),
    ("many", "more than 10000 waypoints"),
    ("missing", "no such waypoints file"),
])
def test_waypoints_files_are_bounded(tmp_path, what, message):
    """A FIFO would hang check, /dev/zero would eat memory: regular files of bounded size and count only."""
    import os

    y = _two_rooms(tmp_path)
    path = tmp_path / "stops.csv"
    if what == "fifo":
        os.mkfifo(path)
    elif what == "zero":
        path.symlink_to("/dev/zero")
    elif what == "big":
        path.write_text("x,y\n" + "1.0,1.0\n" * 200_000)
    elif what == "many":
        path.write_text("".join(f"{1 + i % 4}.25,{1 + i % 8}.25\n" for i in range(10_001)))
    r = CliRunner().invoke(main, ["check", str(y), "--waypoints", str(path)])
    assert r.exit_code in (1, 2), r.output
    assert message in r.output and len(r.output.strip().splitlines()[-1]) < 300


def test_crs_coordinates_on_a_local_frame_map_are_named(tmp_path):
    """A --local-frame map (origin 0, 0 + datum): UTM input gets the datum and the map-frame point to give, and
    info shows the datum."""
    meta = MapMetadata("x.pgm", 0.5, (0.0, 0.0, 0.0),
                       extras={"crs": "EPSG:25830", "datum": {"x": 419745.5, "y": 4623815.75, "crs": "EPSG:25830"}})
    yaml_path, _ = write_map(np.zeros((40, 40), np.int8), meta, tmp_path / "lf")
    r = CliRunner().invoke(main, ["plan", str(yaml_path), "--start", "419746.25", "4623816.25", "--goal", "5", "5"])
    assert r.exit_code == 1
    assert r.output.strip().splitlines()[-1] == (
        "Error: --start (419746.25, 4623816.25) looks like EPSG:25830 coordinates, but this map has a local frame "
        "(build --local-frame): map x, y = CRS x, y - datum (419745.5, 4623815.75); give (0.75, 0.5)")
    r = CliRunner().invoke(main, ["info", str(yaml_path)])
    assert "datum:       (419745.5, 4623815.75) in EPSG:25830: a local frame" in r.output


@pytest.mark.parametrize("argv", [
    ["plan", "{y}", "--start", "1e308", "1e308", "--goal", "101", "201"],
    ["plan", "{y}", "--start", "-1e308", "1e308", "--goal", "101", "201"],
    ["plan", "{y}", "--start", "100.5", "200.5", "--goal", "1e300", "201"],
    ["plan", "{y}", "--pixels", "--start", "1e308", "1", "--goal", "2", "2"],
    ["check", "{y}", "--pairs", "0", "--waypoints", "{w}"],
])
def test_huge_coordinates_give_a_short_message_and_no_numpy_warning(map_yaml, tmp_path, argv):
    """Issue 23: a start at 1e308 m gave numpy's 'invalid value encountered in cast' and a 309-digit echo."""
    import warnings

    w = tmp_path / "w.csv"
    w.write_text("x,y\n1e308,1e308\n101,201\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        r = run(*[a.format(y=map_yaml, w=w) for a in argv])
    assert r.exit_code == 1, r.output
    assert not isinstance(r.exception, Exception) or isinstance(r.exception, SystemExit), r.exception
    assert "outside the map" in r.output and "e+30" in r.output
    assert max(len(line) for line in r.output.splitlines()) < 200, r.output
