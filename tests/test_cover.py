"""Coverage routes (vinemap.cover, vinemap cover): known answers on generated blocks of rows, file formats,
errors and exit codes."""

import itertools
import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from conftest import ROOT
from vinemap.cover import (check_coverage_route, coverage_csv, coverage_feature_collection, coverage_plan,
                           nav2_waypoints)
from vinemap.errors import NoPathError, UsageError

RES = 0.25
R = 1.5
LENGTH = 29.0  # each corridor: 30 m rows, ends 0.5 m inside them


def _block(n_rows=8, spacing_m=3.0, headland_m=6.0, width_m=0.75, length_m=30.0):
    """``n_rows`` vertical rows (occupied, ``width_m`` wide, ``spacing_m`` apart), free headlands of ``headland_m``
    above and below and at the sides (then the map's edge); ``n_rows - 1`` corridors along the inter-row middles,
    their ends 0.5 m inside the rows.  Origin (0, 0)."""
    sp, w, hl, L = (int(round(v / RES)) for v in (spacing_m, width_m, headland_m, length_m))
    H, W = 2 * hl + L, 2 * hl + n_rows * sp
    grid = np.zeros((H, W), np.int8)
    for k in range(n_rows):
        grid[hl:hl + L, hl + k * sp:hl + k * sp + w] = 100
    corridors = []
    for k in range(n_rows - 1):
        x = (hl + k * sp + w + (sp - w) / 2) * RES
        y0, y1 = (H - hl - L) * RES + 0.5, (H - hl) * RES - 0.5
        corridors.append({"parcel": 1, "index": k, "xy": np.array([[x, y0], [x, (y0 + y1) / 2], [x, y1]])})
    return grid, corridors


def _u_turn(d):
    """Length of the shortest forward (Dubins) U-turn between parallel opposite headings ``d`` metres apart:
    two quarter circles and a straight for d >= 2R, else the loop of three arcs (LRL)."""
    if d >= 2 * R:
        return math.pi * R + d - 2 * R
    half = (d + 2 * R) / 2
    h = math.sqrt((2 * R) ** 2 - half ** 2)
    return R * (2 * math.atan2(h, half) + 2 * math.pi - 2 * math.atan2(half, h))


def _best_order(n, cost):
    """Brute force: the cheapest order of corridors 0..n-1 that starts with corridor 0 (each turn joins the ends
    on the side where the last corridor came out: directions alternate)."""
    best = None
    for rest in itertools.permutations(range(1, n)):
        order = (0,) + rest
        total = sum(cost(abs(a - b)) for a, b in zip(order[:-1], order[1:]))
        if best is None or total < best[0] - 1e-9:
            best = (total, order)
    return best


def _check(grid, plan, corridors):
    fc = coverage_feature_collection(plan, frame="map")
    return check_coverage_route(grid, fc, resolution=RES, origin=(0, 0), robot_radius=0.35, corridors=corridors)


def test_snake_order_when_the_turn_radius_is_half_the_spacing():
    """Spacing 3 m = 2R: each U-turn into the next corridor is a half circle (pi R); the route starts at the end
    nearest the map's corner (corridor 0's bottom) and snakes 0, 1, ..., 6; length = corridors + 6 pi R."""
    grid, cors = _block(spacing_m=3.0)
    p = coverage_plan(grid, cors, resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R)
    assert [o["corridor"] for o in p.order] == list(range(7))
    assert [o["direction"] for o in p.order] == [0, 1, 0, 1, 0, 1, 0]
    assert [leg.kind for leg in p.legs] == ["corridor", "turn"] * 6 + ["corridor"]
    assert p.length_m == pytest.approx(7 * LENGTH + 6 * math.pi * R, abs=0.02)
    assert p.corridor_length_m == pytest.approx(7 * LENGTH)
    d = p.to_dict()
    assert d["corridors"] == {"total": 7, "covered": 7, "coverage": 1.0, "drivable": 7, "drivable_coverage": 1.0,
                              "skipped": []}
    assert d["lower_bound_m"] == pytest.approx(7 * LENGTH + 6 * math.pi * R, abs=0.02)
    assert 1.0 - 1e-4 <= d["ratio"] <= 1.001
    assert p.start == pytest.approx(tuple(cors[0]["xy"][0]))
    assert _check(grid, p, cors)["failures"] == []


def test_skip_pattern_when_the_turn_radius_exceeds_half_the_spacing():
    """Spacing 2.5 m < 2R and a headland too shallow (1.8 m) for the loop a forward U-turn into the next corridor
    needs: no two adjacent corridors follow each other; the order is the cheapest of all orders (brute force over
    the U-turn lengths 'pi R + k s - 2R' for a jump of k corridors)."""
    grid, cors = _block(spacing_m=2.5, headland_m=1.8)
    p = coverage_plan(grid, cors, resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R)
    order = [o["corridor"] for o in p.order]
    assert sorted(order) == list(range(7)) and order[0] == 0
    assert all(abs(a - b) >= 2 for a, b in zip(order[:-1], order[1:]))
    best, _ = _best_order(7, lambda k: _u_turn(2.5 * k) if k >= 2 else math.inf)
    turns = sum(_u_turn(2.5 * abs(a - b)) for a, b in zip(order[:-1], order[1:]))
    assert turns == pytest.approx(best, abs=1e-6)
    assert {leg.kind for leg in p.legs} == {"corridor", "turn"}
    assert p.length_m == pytest.approx(7 * LENGTH + best, abs=0.03)
    assert _check(grid, p, cors)["failures"] == []


def test_with_room_for_the_loop_the_order_is_the_cheapest_with_it():
    """The same rows with a 6 m headland: the loop turn (three arcs) into the next corridor fits, and the order is
    the cheapest over all orders with it; the lower bound is the corridors plus 6 skip turns (the cheapest way
    out of every corridor), within 1 % of the length."""
    grid, cors = _block(spacing_m=2.5, headland_m=6.0)
    p = coverage_plan(grid, cors, resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R)
    order = [o["corridor"] for o in p.order]
    best, _ = _best_order(7, lambda k: _u_turn(2.5 * k))
    turns = sum(_u_turn(2.5 * abs(a - b)) for a, b in zip(order[:-1], order[1:]))
    assert turns == pytest.approx(best, abs=1e-6)
    assert p.lower_bound_m == pytest.approx(7 * LENGTH + 6 * _u_turn(5.0), abs=0.03)
    assert p.length_m / p.lower_bound_m < 1.01


def test_reeds_shepp_turns_are_never_longer_than_forward_ones():
    """With reversing allowed (Reeds-Shepp, which includes every forward curve) the route covers the same
    corridors and is no longer than the forward-only (Dubins) one; every leg is free."""
    for headland in (1.8, 6.0):
        grid, cors = _block(spacing_m=2.5, headland_m=headland)
        kw = dict(resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R)
        rs = coverage_plan(grid, cors, turns="reeds-shepp", **kw)
        db = coverage_plan(grid, cors, turns="dubins", **kw)
        assert len(rs.order) == len(db.order) == 7
        assert rs.length_m <= db.length_m + 1e-6
        assert _check(grid, rs, cors)["failures"] == []


def test_a_blocked_corridor_is_left_out_with_the_reason_and_return_closes_the_route():
    grid, cors = _block(spacing_m=3.0)
    grid[60:64, 20:80] = 100  # across corridors 0..4 in the middle
    p = coverage_plan(grid, cors, resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R,
                      start=(1.0, 1.0), return_to_start=True)
    assert {s["corridor"] for s in p.skipped} >= {1, 2, 3}
    assert all(s["reason"] for s in p.skipped)
    assert p.coverage < 1.0
    assert np.allclose(p.legs[0].xy[0], (1.0, 1.0)) and np.allclose(p.legs[-1].xy[-1], (1.0, 1.0))
    assert p.legs[0].kind == "transfer" and p.legs[-1].kind == "transfer"
    assert _check(grid, p, cors)["failures"] == []


def test_bad_input_raises_one_clear_error():
    grid, cors = _block()
    kw = dict(resolution=RES, origin=(0, 0))
    with pytest.raises(UsageError, match="turn_radius == 0, must be a finite number > 0"):
        coverage_plan(grid, cors, turn_radius=0, **kw)
    with pytest.raises(UsageError, match="turns == 'spiral', must be one of 'dubins', 'reeds-shepp'"):
        coverage_plan(grid, cors, turns="spiral", **kw)
    with pytest.raises(UsageError, match=r"corridor 1: 'xy' must be a \(K, 2\) array"):
        coverage_plan(grid, [cors[0], {"xy": [[1.0, 2.0]]}], **kw)
    with pytest.raises(NoPathError, match=r"start \(-5, 3\) lies outside the map"):
        coverage_plan(grid, cors, start=(-5, 3), **kw)
    with pytest.raises(NoPathError, match=r"start \(6\.25, 10\) is blocked for a 0\.35 m robot"):
        coverage_plan(grid, cors, start=(6.25, 10.0), **kw)


def test_files_round_trip_and_check_finds_what_is_wrong():
    """GeoJSON legs (float32-exact coordinates), CSV points and the nav2 waypoint YAML hold the same route;
    check_coverage_route flags a blocked leg, a broken chain and a corridor leg off its corridor."""
    import yaml

    grid, cors = _block(spacing_m=3.0)
    p = coverage_plan(grid, cors, resolution=RES, origin=(0, 0), robot_radius=0.35, turn_radius=R)
    off = (0.5, 0.25)
    fc = json.loads(json.dumps(coverage_feature_collection(p, frame="vinemap_route", offset=off)))
    assert fc["vinemap"]["kind"] == "coverage" and fc["vinemap"]["frame_origin"] == [0.5, 0.25]
    assert [f["properties"]["kind"] for f in fc["features"]] == [leg.kind for leg in p.legs]
    pts = np.concatenate([np.array(f["geometry"]["coordinates"]) for f in fc["features"]])
    assert np.array_equal(pts.astype(np.float32).astype(float), pts)
    legs_xy = np.concatenate([leg.xy for leg in p.legs]) - off
    assert np.abs(pts - legs_xy).max() <= 2 ** -11 + 1e-12
    rows = coverage_csv(p, offset=off).decode().splitlines()
    assert rows[0] == "x,y,heading,leg,kind,reverse" and len(rows) - 1 == len(pts)
    csv = np.array([[float(v) for v in r.split(",")[:2]] for r in rows[1:]])
    assert np.abs(csv - pts).max() < 1e-4
    goal = yaml.safe_load(nav2_waypoints(p, frame="vinemap_route", offset=off))
    poses = goal["poses"]
    assert {q["header"]["frame_id"] for q in poses} == {"vinemap_route"}
    q0 = poses[0]["pose"]
    assert q0["position"] == {"x": pts[0, 0], "y": pts[0, 1], "z": 0.0}
    o = q0["orientation"]
    assert o["x"] == 0.0 and o["y"] == 0.0 and o["z"] ** 2 + o["w"] ** 2 == pytest.approx(1.0)
    assert 2 * math.atan2(o["z"], o["w"]) == pytest.approx(math.pi / 2, abs=1e-6)  # corridor 0 drives north
    good = check_coverage_route(grid, fc, resolution=RES, origin=(0, 0), robot_radius=0.35, corridors=cors)
    assert good["failures"] == [] and good["legs"] == len(p.legs)
    bad = json.loads(json.dumps(fc))
    bad["features"][1]["geometry"]["coordinates"][3] = [30.0, 20.0]  # through rows
    bad["features"][5]["geometry"]["coordinates"][0][0] += 0.1  # a turn 10 cm off the corridor it leaves
    bad["features"][2]["properties"]["corridor"] = 5
    r = check_coverage_route(grid, bad, resolution=RES, origin=(0, 0), robot_radius=0.35, corridors=cors)
    assert r["blocked_legs"] == [1] and r["broken_chain"] == [5] and r["off_corridor"] == [2]
    assert len(r["failures"]) == 3


def _build_map(tmp_path, grid, cors):
    """A map folder with the block: YAML, PGM and a row GeoJSON the YAML names."""
    from vinemap.io.mapfile import MapMetadata, write_map

    yaml_path, _ = write_map(grid, MapMetadata("block.pgm", RES, (0.0, 0.0, 0.0)), tmp_path / "block")
    rows = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"kind": "corridor", "parcel": c["parcel"], "index": c["index"]},
         "geometry": {"type": "LineString", "coordinates": c["xy"].tolist()}} for c in cors]}
    (tmp_path / "block_rows.geojson").write_text(json.dumps(rows))
    text = yaml_path.read_text() + "files:\n  rows_geojson: block_rows.geojson\n"
    yaml_path.write_text(text)
    return yaml_path


def test_cover_on_the_command_line(tmp_path):
    """vinemap cover writes the four files (atomically, refusing to overwrite), prints the report; check --route
    passes the route; exit 1 under --min-coverage; bad options exit 2 naming them."""
    from vinemap.cli import main

    grid, cors = _block(spacing_m=3.0)
    y = _build_map(tmp_path, grid, cors)
    out = tmp_path / "out" / "route"
    r = CliRunner().invoke(main, ["cover", str(y), "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "corridors: 7/7 covered (100.0%)" in r.output
    names = sorted(p.name for p in out.parent.iterdir())
    assert names == ["route.csv", "route.geojson", "route.png", "route.waypoints.yaml"]
    r = CliRunner().invoke(main, ["cover", str(y), "-o", str(out)])
    assert r.exit_code == 1 and "output exists; pass --overwrite" in r.output
    r = CliRunner().invoke(main, ["cover", str(y), "-o", str(out), "--overwrite", "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.output)
    assert doc["corridors"]["covered"] == 7 and doc["frame"] == "vinemap_route" and len(doc["files"]) == 4
    r = CliRunner().invoke(main, ["check", str(y), "--route", str(out.with_suffix(".geojson")), "--robot-radius",
                                  "0.35", "--pairs", "0"])
    assert r.exit_code == 0, r.output
    assert "coverage route" in r.output and "0 leg(s) not free for a 0.35 m robot, 0 not chained" in r.output
    grid[60:64, 20:80] = 100
    (tmp_path / "blocked").mkdir()
    y2 = _build_map(tmp_path / "blocked", grid, cors)
    r = CliRunner().invoke(main, ["cover", str(y2)])
    assert r.exit_code == 1 and "under --min-coverage 95%" in r.output and "Traceback" not in r.output
    r = CliRunner().invoke(main, ["cover", str(y), "--turn-radius", "0"])
    assert r.exit_code == 2 and "--turn-radius == 0.0, must be > 0" in r.output
    r = CliRunner().invoke(main, ["cover", str(y), "--start", "-50", "1"])
    assert r.exit_code == 1 and "start (-50, 1) lies outside the map" in r.output
    r = CliRunner().invoke(main, ["cover", str(ROOT / "maps" / "sample_tile.yaml")])
    assert r.exit_code == 1 and "the YAML names no row file" in r.output
    r = CliRunner().invoke(main, ["cover", str(y), "-o", str(tmp_path / "block_rows.geojson"), "--overwrite"])
    assert r.exit_code != 0 and (tmp_path / "block_rows.geojson").read_text().startswith('{"type"')


@pytest.mark.slow
def test_cover_on_a_real_tile_drives_only_valid_chained_legs(pnoa_dir, tmp_path):
    """A vineyard training tile's row map (built with the shipped models): every leg of its coverage route is
    free for the robot, chained to the one before and on its corridor; most corridors are covered."""
    from vinemap.cli import main

    tile = "pnoa_0398_3-1_0"
    r = CliRunner().invoke(main, ["build", str(pnoa_dir / "train" / f"{tile}.tif"), "--rows", "-o",
                                  str(tmp_path / tile)])
    assert r.exit_code == 0, r.output
    y = tmp_path / tile / f"{tile}.yaml"
    out = tmp_path / "cover"
    r = CliRunner().invoke(main, ["cover", str(y), "-o", str(out), "--json", "--min-coverage", "0"])
    assert r.exit_code == 0, r.output
    rep = json.loads(r.output)
    assert rep["corridors"]["coverage"] >= 0.9 and rep["ratio"] is not None
    assert rep["length_m"] >= max(rep["lower_bound_m"], rep["ends_bound_m"]) - 1e-6  # the bounds are bounds
    r = CliRunner().invoke(main, ["check", str(y), "--route", str(out.with_suffix(".geojson")), "--robot-radius",
                                  "0.35", "--pairs", "0", "--json"])
    assert r.exit_code == 0, r.output
    route = json.loads(r.output)["route"]
    assert route["kind"] == "coverage" and route["legs"] == sum(rep["legs"].values())
    assert route["blocked_legs"] == [] and route["broken_chain"] == [] and route["off_corridor"] == []


def test_a_run_out_stops_short_of_a_blocked_cell_corner_its_samples_pass():
    """The straight run-out out of a corridor end ends where transfers start their grid search (its cell must be
    free) and the route is checked segment by segment: a blocked cell whose corner the ray clips between two of
    its samples (0.1 m apart here) must end it.  The ray (heading -17.5 degrees, from cell coordinates
    (3.59, 4.78)) clips cell (4, 8) between 0.7 and 0.8 m; 0.5 m is the longest run-out in 0.25 m steps whose
    segment touches no blocked cell (pnoa_0398_3-1_1: the run-in of a 102-corridor parcel's first corridor ended
    on such a cell, so no transfer reached the parcel)."""
    from vinemap.cover.space import MapSpace, runout

    grid = np.zeros((24, 60), np.int8)
    grid[4, 8] = 100
    m = MapSpace(grid, resolution=RES, origin=(0, 0), robot_radius=0.0, unknown="obstacle")
    r0, c0 = 3.59, 4.78
    pose = np.array([(c0 + 0.5) * RES, (24 - r0 - 0.5) * RES, 5.97740827])
    d = np.array([math.cos(pose[2]), math.sin(pose[2])])
    samples = pose[:2] + np.arange(0.0, 10.0, 0.1)[:, None] * d
    assert m.free_at(samples).all()  # every sample of the ray is free: only the exact test sees the corner
    assert m.cell(pose[:2] + 0.75 * d) == (4, 8)
    clear, longest = runout(m, pose, R)
    assert longest == 0.5 and clear <= longest
    assert m.segments_free(np.stack([pose[:2], pose[:2] + longest * d]))
