"""Route graphs (vinemap.routes): known answers on a generated block of rows, nav2's real loader, check_route."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from vinemap.plan import astar_searcher, free_space, xy_to_cell
from vinemap.routes import ROUTE_FRAME, check_route, route_feature_collection, route_graph, shortest_routes

RES = 0.25
#: nav2's route graph loader: $VINEMAP_NAV2_LOADER, else beside the data ($VINEMAP_DATA is shared/data/pnoa)
LOADER = Path(os.environ.get("VINEMAP_NAV2_LOADER") or (
    Path(os.environ["VINEMAP_DATA"]).resolve().parents[1] if os.environ.get("VINEMAP_DATA") else ROOT.parent / "shared")
    / "tools" / "nav2-route-loader" / "nav2_route_graphload")


def _block(n_rows=10, spacing_px=12, top=20, bottom=180, width_px=4, H=200, W=160):
    """A generated vineyard block: ``n_rows`` vertical rows (occupied), free headlands above and below; the
    corridors' mid-lines run between the rows, 2 px inside the rows' ends.  Origin (0, 0)."""
    grid = np.zeros((H, W), np.int8)
    x0 = 20
    for k in range(n_rows):
        grid[top:bottom, x0 + k * spacing_px:x0 + k * spacing_px + width_px] = 100
    corridors = []
    for k in range(n_rows - 1):
        col = x0 + k * spacing_px + width_px + (spacing_px - width_px) / 2 - 0.5  # continuous column
        x = (col + 0.5) * RES
        y_lo, y_hi = (H - (bottom - 2) - 0.5) * RES, (H - (top + 2) - 0.5) * RES
        corridors.append({"parcel": 1, "index": k, "xy": np.array([[x, y_lo], [x, (y_lo + y_hi) / 2], [x, y_hi]])})
    return grid, corridors


def _shortest(edges, start):
    return shortest_routes([(e["start"], e["end"], e["cost"]) for e in edges], start)


def test_block_of_rows_gives_the_known_graph():
    """9 corridors: 18 ends, an edge each way along each corridor (its mid-line, its length), links each way
    between ends through the headlands, one piece; every route between two ends no longer than 1.3x A* on the
    inflated map (here within 1.01x: the links are A* paths)."""
    grid, corridors = _block()
    g = route_graph(grid, corridors, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    assert len(g.nodes) == 18 and not g.skipped and g.components == (18,)
    cor = [e for e in g.edges if e["kind"] == "corridor"]
    assert len(cor) == 18
    for e in cor:
        c = corridors[e["corridor"]]
        assert e["cost"] == pytest.approx(c["xy"][-1, 1] - c["xy"][0, 1])
        np.testing.assert_array_equal(np.sort(e["xy"], axis=0), np.sort(c["xy"], axis=0))
    assert {e["kind"] for e in g.edges} == {"corridor", "headland"}  # one parcel: no tracks
    pairs = {(e["start"], e["end"]) for e in g.edges}
    assert all((b, a) in pairs for a, b in pairs)  # both directions
    ids = [n["id"] for n in g.nodes] + [e["id"] for e in g.edges]
    assert len(set(ids)) == len(ids) and min(ids) == 1
    # adjacent corridors' ends on the same side are joined directly
    by = {(n["corridor"], n["end"]): n["id"] for n in g.nodes}
    for k in range(8):
        for end in (0, 1):
            assert (by[k, end], by[k + 1, end]) in pairs
    free = free_space(grid, robot_radius=0.35, resolution=RES)
    search = astar_searcher(free)
    pts = np.array([n["xy"] for n in g.nodes])
    rr, cc = xy_to_cell(pts[:, 0], pts[:, 1], resolution=RES, origin=(0, 0), shape=grid.shape)
    worst = 0.0
    for i, a in enumerate(g.nodes):
        dist = _shortest(g.edges, a["id"])
        for j, b in enumerate(g.nodes):
            if i < j:
                astar = search((rr[i], cc[i]), (rr[j], cc[j]))[1] * RES
                worst = max(worst, dist[b["id"]] / astar)
    assert worst <= 1.3


def test_route_file_loads_in_nav2s_loader(tmp_path):
    """The GeoJSON loads in nav2's own GeoJsonGraphFileLoader with the counts vinemap reports; nav2's float32
    coordinates are within 1 cm of vinemap's (the frame's numbers are small); costs and metadata survive."""
    if not LOADER.exists():
        pytest.skip(f"nav2's route graph loader not found at {LOADER} (set VINEMAP_NAV2_LOADER)")
    grid, corridors = _block()
    shift = np.array([419745.5, 4623815.75])  # a UTM map frame: the file is written relative to its corner
    cors = [dict(c, xy=c["xy"] + shift) for c in corridors]
    g = route_graph(grid, cors, resolution=RES, origin=tuple(shift), robot_radius=0.35)
    fc = route_feature_collection(g, frame=ROUTE_FRAME, offset=shift)
    p = tmp_path / "route.geojson"
    p.write_text(json.dumps(fc))
    r = subprocess.run([str(LOADER), str(p), "--dump", str(tmp_path / "dump.json")], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == f"nodes={len(g.nodes)} edges={len(g.edges)} frame={ROUTE_FRAME}"
    dump = json.loads((tmp_path / "dump.json").read_text())
    ours = {n["id"]: n["xy"] - shift for n in g.nodes}
    for n in dump["nodes"]:
        assert np.hypot(n["x"] - ours[n["id"]][0], n["y"] - ours[n["id"]][1]) < 0.01
    costs = {e["id"]: e["cost"] for e in g.edges}
    kinds = {e["id"]: e["kind"] for e in g.edges}
    for e in dump["edges"]:
        assert e["cost"] == pytest.approx(costs[e["id"]], abs=1e-3)
        assert e["metadata"]["kind"] == kinds[e["id"]]
    assert fc["vinemap"]["frame_origin"] == list(shift)


def test_check_route_finds_what_is_wrong():
    grid, corridors = _block()
    g = route_graph(grid, corridors, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    fc = route_feature_collection(g, frame="map")
    ok = check_route(grid, fc, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35, corridors=corridors)
    assert ok["failures"] == [] and ok["pieces"] == [18] and ok["edges"] == len(g.edges)
    # a pallet dropped in the upper headland blocks the links through it
    blocked = grid.copy()
    blocked[2:18, 60:64] = 100
    r = check_route(blocked, fc, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    assert r["blocked_edges"] and r["failures"][0].startswith(f"{len(r['blocked_edges'])} edge(s) not free for "
                                                             f"a 0.35 m robot, e.g. edge ")
    # a corridor edge moved 0.5 m off its mid-line
    moved = json.loads(json.dumps(fc))
    edge = next(f for f in moved["features"] if f["properties"].get("metadata", {}).get("kind") == "corridor")
    for p in edge["geometry"]["coordinates"][0]:
        p[0] += 0.5
    r = check_route(grid, moved, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35, corridors=corridors)
    assert r["off_corridor"] == [edge["properties"]["id"]]
    # only the corridor edges: nine pieces where the map joins them through the headlands
    cut = dict(fc, features=[f for f in fc["features"] if f["geometry"]["type"] == "Point"
                             or f["properties"]["metadata"]["kind"] == "corridor"])
    r = check_route(grid, cut, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    assert r["pieces"] == [2] * 9
    assert r["failures"] == ["the graph is in 9 pieces, 9 of them in one free area of the map: the map connects "
                             "what the graph does not"]
    # what nav2's loader refuses
    bad = json.loads(json.dumps(fc))
    bad["features"][-1]["properties"]["endid"] = 99999
    bad["features"][0]["properties"]["id"] = bad["features"][1]["properties"]["id"]
    r = check_route(grid, bad, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    assert any("names no node" in f for f in r["failures"]) and any("is used twice" in f for f in r["failures"])


def test_a_corridor_the_robot_cannot_follow_is_left_out_with_the_reason():
    """A vine leaning into one corridor (within the robot radius of the whole width): the corridor is not in the
    graph, the others are, and the report says why."""
    grid, corridors = _block()
    grid[100:104, 44:56] = 100  # across corridor 1 (columns 36..47 between rows at 32 and 44)
    grid[100:104, 36:44] = 100
    g = route_graph(grid, corridors, resolution=RES, origin=(0.0, 0.0), robot_radius=0.35)
    assert [s["corridor"] for s in g.skipped] == [1, 2]
    assert all(s["reason"] for s in g.skipped)
    assert len(g.nodes) == 14


def test_the_sample_row_map_ships_a_route_graph_nav2_loads():
    """build --rows wrote maps/rows/ with NAME.TAG_route.geojson (named in the YAML's files:): nav2's loader
    reads it with the counts the file states, in the vinemap_route frame; check_route finds it sound on the
    map it ships with (every edge free for the 0.35 m robot, one piece, corridor edges on their mid-lines)."""
    from vinemap.io.mapfile import map_files, read_map
    from vinemap.io.vector import read_corridors

    m = read_map(ROOT / "maps" / "rows" / "sample_tile.yaml")
    files = map_files(m)
    doc = json.loads(files["route_geojson"].read_text())
    meta = doc["vinemap"]
    assert meta["frame"] == ROUTE_FRAME and meta["frame_origin"] == list(m.metadata.origin[:2])
    assert meta["robot_radius_m"] == 0.35 and meta["components"] == [meta["nodes"]]
    cors = read_corridors(files["rows_geojson"])
    assert meta["nodes"] == 2 * (len(cors) - len(meta["skipped_corridors"])) and meta["nodes"] >= 0.9 * 2 * len(cors)
    r = check_route(m.grid, doc, resolution=m.metadata.resolution, origin=m.metadata.origin, robot_radius=0.35,
                    corridors=cors)
    assert r["failures"] == [] and r["nodes"] == meta["nodes"] and r["edges"] == meta["edges"]
    if LOADER.exists():
        out = subprocess.run([str(LOADER), str(files["route_geojson"])], capture_output=True, text=True, timeout=60)
        assert out.returncode == 0, out.stderr
        assert out.stdout.strip() == f"nodes={meta['nodes']} edges={meta['edges']} frame={ROUTE_FRAME}"


def test_local_frame_map_gets_its_route_graph_in_the_map_frame(tmp_path):
    """With --local-frame the map frame's numbers are small already: the graph is in frame 'map', unshifted,
    and its nodes sit at the row file's corridor ends minus the datum."""
    from click.testing import CliRunner

    from conftest import SAMPLE
    from vinemap.cli import main
    from vinemap.io.mapfile import map_files, read_map

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "--rows", "--local-frame", "--robot-radius", "0.3",
                                  "-o", str(tmp_path)])
    assert r.exit_code == 0, r.output
    m = read_map(tmp_path / "sample_tile.yaml")
    files = map_files(m)
    doc = json.loads(files["route_geojson"].read_text())
    assert doc["vinemap"]["frame"] == "map" and doc["vinemap"]["frame_origin"] == [0.0, 0.0]
    assert doc["vinemap"]["robot_radius_m"] == 0.3
    assert {f["properties"]["frame"] for f in doc["features"] if f["geometry"]["type"] == "Point"} == {"map"}
    datum = m.metadata.extras["datum"]
    rows = json.loads(files["rows_geojson"].read_text())
    ends = {tuple(np.round(np.array(f["geometry"]["coordinates"][k]) - (datum["x"], datum["y"]), 3))
            for f in rows["features"] if f["properties"]["kind"] == "corridor" for k in (0, -1)}
    nodes = {tuple(f["geometry"]["coordinates"]) for f in doc["features"] if f["geometry"]["type"] == "Point"}
    assert nodes and nodes <= ends
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "--robot-radius", "0.3", "-o", str(tmp_path / "x")])
    assert r.exit_code == 2 and "--robot-radius needs --rows" in r.output


def test_check_route_on_the_command_line(tmp_path):
    """vinemap check --route: the shipped row map's graph passes; a graph nav2 would refuse fails with the reason
    in one line; a map without a route graph says so before any planning."""
    from click.testing import CliRunner

    from vinemap.cli import main
    from vinemap.io.mapfile import map_files

    rows_yaml = ROOT / "maps" / "rows" / "sample_tile.yaml"
    r = CliRunner().invoke(main, ["check", str(rows_yaml), "--route", "--robot-radius", "0.35", "--pairs", "0"])
    assert r.exit_code == 0, r.output
    assert "nodes" in r.output and "1 piece(s); 0 edge(s) not free for a 0.35 m robot, 0 corridor edge(s) off " \
                                   "their mid-line" in r.output
    doc = json.loads(map_files(rows_yaml)["route_geojson"].read_text())
    edge = doc["features"][-1]["properties"]
    edge["endid"] = 99999
    bad = tmp_path / "bad.geojson"
    bad.write_text(json.dumps(doc))
    r = CliRunner().invoke(main, ["check", str(rows_yaml), "--route", str(bad), "--robot-radius", "0.35",
                                  "--pairs", "0"])
    assert r.exit_code == 1 and "Traceback" not in r.output
    assert (f"not navigable: route graph: edge {edge['id']}: startid {edge['startid']} or endid 99999 names no "
            f"node (nav2's loader refuses the graph)") in r.output
    r = CliRunner().invoke(main, ["check", str(ROOT / "maps" / "sample_tile.yaml"), "--route"])
    assert r.exit_code == 1 and "the YAML names no route graph (files: route_geojson)" in r.output
    assert "connected pairs" not in r.output
