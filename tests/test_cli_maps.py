"""Tests of ``vinemap info`` (vinemap._cli_maps)."""

import json
import re

import numpy as np
import pytest
from click.testing import CliRunner

from vinemap.cli import main
from vinemap.io.mapfile import MapMetadata, write_map

U, F, O = -1, 0, 100


@pytest.fixture
def sample_map(tmp_path):
    grid = np.zeros((4, 10), np.int8)  # 40 cells: 28 free, 8 occupied, 4 unknown
    grid[0, :8] = O
    grid[3, :4] = U
    meta = MapMetadata("x.pgm", 0.5, (419595.5, 4623566.5, 0.0), extras={"crs": "EPSG:25830"})
    yaml_path, _ = write_map(grid, meta, tmp_path / "maps" / "sample")
    return yaml_path


def test_info_text(sample_map):
    result = CliRunner().invoke(main, ["info", str(sample_map)])
    assert result.exit_code == 0, result.output
    out = result.output
    assert "size:        10 x 4 cells (width x height)" in out
    assert "resolution:  0.5 m/cell" in out
    assert "origin:      [419595.5, 4623566.5, 0.0]" in out
    assert "extent:      5 x 2 m (x 419595.5 .. 419600.5, y 4623566.5 .. 4623568.5)" in out
    assert "free:        70.0 %" in out
    assert "occupied:    20.0 %" in out
    assert "unknown:     10.0 %" in out
    assert "crs:         EPSG:25830" in out
    assert "mode trinary" in out


def test_info_json(sample_map):
    result = CliRunner().invoke(main, ["info", str(sample_map), "--json"])
    assert result.exit_code == 0, result.output
    s = json.loads(result.output)
    assert (s["width"], s["height"]) == (10, 4)
    assert s["resolution"] == 0.5
    assert s["origin"] == [419595.5, 4623566.5, 0.0]
    assert s["extent_m"] == [5.0, 2.0]
    assert s["shares"] == {"free": 0.7, "occupied": 0.2, "unknown": 0.1}
    assert s["crs"] == "EPSG:25830"
    assert re.fullmatch(r"sample\.[0-9a-f]{8}\.pgm", s["image"]) and s["files"] == {}


def test_info_without_crs(tmp_path):
    yaml_path, _ = write_map(np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 1.0, (0, 0, 0)), tmp_path / "m")
    result = CliRunner().invoke(main, ["info", str(yaml_path)])
    assert result.exit_code == 0
    assert "crs:         (none)" in result.output
    assert json.loads(CliRunner().invoke(main, ["info", str(yaml_path), "--json"]).output)["crs"] is None


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("image: sample.pgm\nresolution: 0.5\norigin: [0, 0]\nnegate: 0\n"
         "occupied_thresh: 0.65\nfree_thresh: 0.196\n", "origin: should have 3 elements, not 2"),
        ("image: sample.pgm\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
         "missing required key 'resolution'"),
        ("image: gone.pgm\nresolution: 0.5\norigin: [0, 0, 0]\nnegate: 0\n"
         "occupied_thresh: 0.65\nfree_thresh: 0.196\n", "image: file not found"),
    ],
)
def test_info_bad_map_is_one_line_exit_1(sample_map, text, message):
    bad = sample_map.parent / "bad.yaml"
    bad.write_text(text)
    result = CliRunner().invoke(main, ["info", str(bad)])
    assert result.exit_code == 1
    lines = result.output.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("Error: ")
    assert str(bad) in lines[0] and message in lines[0]


def test_info_missing_file_exit_1(tmp_path):
    result = CliRunner().invoke(main, ["info", str(tmp_path / "nope.yaml")])
    assert result.exit_code == 1
    assert len(result.output.strip().splitlines()) == 1
    assert "not found" in result.output


def test_info_help_has_example():
    result = CliRunner().invoke(main, ["info", "--help"])
    assert result.exit_code == 0
    assert "$ vinemap info maps/sample.yaml" in result.output
    assert "--json" in result.output


def test_verbose_says_what_each_command_does(sample_map, tmp_path):
    """-v adds INFO lines to info, check, plan and segment too, not only to build."""
    from conftest import SAMPLE

    for args in (["info", str(sample_map)], ["check", str(sample_map), "--pairs", "1"],
                 ["plan", str(sample_map), "--pixels", "--start", "0", "0", "--goal", "1", "0"],
                 ["segment", str(SAMPLE), "-o", str(tmp_path), "--overwrite"]):
        quiet = CliRunner().invoke(main, args)
        loud = CliRunner().invoke(main, ["-v", *args])
        assert "INFO:" not in quiet.output and "INFO:" in loud.output, args
