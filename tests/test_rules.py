"""The orchard and track rules of the default map, on drawn images with known answers."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from vinemap.orchards import OrchardRule, crown_candidates, orchard_mask
from vinemap.tracks import TrackRule, track_mask
from vinemap.traversability import GroundRule, load_traversability, save_traversability

RES = 0.25  # m/px
SOIL = (205, 180, 140)
CROWN = (70, 80, 50)


def _field(h=1000, w=1000, seed=0):
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = SOIL
    noise = rng.integers(-6, 7, (h, w, 1))
    return np.clip(img.astype(int) + noise, 0, 255).astype(np.uint8)


def _lattice(img, x0, y0, x1, y1, dx_m, dy_m, radius_m=1.0, jitter_m=0.0, seed=1):
    rng = np.random.default_rng(seed)
    pts = []
    for y in np.arange(y0, y1, dy_m / RES):
        for x in np.arange(x0, x1, dx_m / RES):
            j = rng.normal(0, jitter_m / RES, 2) if jitter_m else (0, 0)
            p = (int(round(x + j[0])), int(round(y + j[1])))
            cv2.circle(img, p, int(round(radius_m / RES)), CROWN, -1)
            pts.append(p)
    return np.array(pts)


def test_crowns_are_found_at_their_centres():
    img = _field()
    pts = _lattice(img, 100, 100, 900, 900, 6.0, 6.0)
    xy = crown_candidates(img, OrchardRule())
    assert len(xy) == len(pts)
    d = np.hypot(*(xy[:, None, :] - pts[None, :, :]).transpose(2, 0, 1)).min(1)
    assert d.max() < 0.25  # px: a crown's centroid, not the corner of its cell


def test_a_regular_orchard_is_occupied_whole_with_a_margin():
    img = _field()
    _lattice(img, 200, 200, 800, 800, 6.0, 5.0)  # 150 m x 150 m of trees 6 x 5 m apart
    m = orchard_mask(img)
    inside = m[220:770, 220:770]  # (the four corner trees have two neighbours, not four: corners are cut)
    assert inside.all()  # the soil between the trees too
    assert not m[:100].any() and not m[900:].any() and not m[:, :100].any() and not m[:, 900:].any()
    # the parcel ends about one spacing (5-6 m = 20-24 px) beyond the outer trees
    rows = np.flatnonzero(m[:, 500])
    assert 200 - 30 <= rows.min() <= 200 - 12


@pytest.mark.parametrize("what", ["goblet vines 2.5 m apart", "scattered trees", "too few trees"])
def test_what_is_not_an_orchard(what):
    img = _field()
    if what == "goblet vines 2.5 m apart":
        _lattice(img, 100, 100, 900, 900, 2.5, 2.5, radius_m=0.6)
    elif what == "scattered trees":
        rng = np.random.default_rng(3)
        for x, y in rng.integers(50, 950, (120, 2)):
            cv2.circle(img, (int(x), int(y)), 5, CROWN, -1)
    else:
        _lattice(img, 300, 300, 300 + 7 * 24, 300 + 6 * 24, 6.0, 6.0)  # 7 x 6 = 42 trees < 60
    assert not orchard_mask(img).any()


def test_two_orchards_across_a_road_are_not_bridged():
    img = _field(800, 1200)
    _lattice(img, 40, 40, 560, 760, 6.0, 6.0)
    _lattice(img, 640, 40, 1160, 760, 6.0, 6.0)  # the outer rows 80 px = 20 m apart
    m = orchard_mask(img)
    assert m[400, 300] and m[400, 900]
    assert not m[100:700, 598:602].any()


def test_a_straight_bright_track_is_found_and_narrow_strips_are_not():
    rng = np.random.default_rng(0)
    img = np.empty((800, 800, 3), np.uint8)
    img[:] = (120, 110, 80)
    img = np.clip(img.astype(int) + rng.integers(-8, 9, (800, 800, 1)), 0, 255).astype(np.uint8)
    cv2.line(img, (0, 100), (799, 500), (215, 205, 185), int(round(5 / RES)))  # a 5 m track, 200 m long
    for y in range(560, 790, 12):  # 1.5 m bright strips 3 m apart: vine inter-rows
        img[y:y + 6, 100:700] = (215, 205, 185)
    cv2.circle(img, (650, 150), int(round(8 / RES)), (215, 205, 185), -1)  # a round bare patch
    t = track_mask(img)
    on = np.array([t[int(round(100 + 400 * x / 799)), x] for x in range(50, 750, 25)])
    assert on.all()
    # across the track (it climbs 1 in 2): the 5 m strip grown by 1 m, centred where it was drawn
    ux, uy = -400 / np.hypot(799, 400), 799 / np.hypot(799, 400)  # the unit normal
    for off_m, expect in ((0, True), (2.0, True), (-2.0, True), (5.5, False), (-5.5, False)):
        for x in (200, 400, 600):
            y = 100 + 400 * x / 799
            px, py = int(round(x + ux * off_m / RES)), int(round(y + uy * off_m / RES))
            assert t[py, px] == expect, (off_m, x)
    assert not t[560:790, 120:680].any()
    assert not t[150, 650]
    assert t.sum() < 1.6 * (5 + 2 * 1.0) / RES * np.hypot(800, 400)  # the track and its 1 m growth only


def test_rules_round_trip_and_older_files_have_none(tmp_path):
    from test_traversability import _model, _resave

    m = replace(_model(), orchard=OrchardRule(min_trees=80), tracks=TrackRule(length=50.0),
                ground=GroundRule(luminance=0.3))
    back = load_traversability(save_traversability(m, tmp_path / "t.npz"))
    assert back.orchard == OrchardRule(min_trees=80) and back.tracks == TrackRule(length=50.0)
    assert back.ground == GroundRule(luminance=0.3)

    def as_v2(meta):
        meta.update(format_version=2)

    _resave(tmp_path / "t.npz", tmp_path / "v2.npz", edit_meta=as_v2)
    old = load_traversability(tmp_path / "v2.npz")
    assert old.orchard is None and old.tracks is None and old.ground is None


def test_the_shipped_stage_has_the_three_rules():
    m = load_traversability()
    # the settings map_eval.nested_choice picked on the four tiles (recorded in the stage's info)
    chosen = m.info["chosen"]
    assert {k: chosen[k] for k in ("threshold", "ground_luminance", "track_contrast")} == {
        "threshold": 0.35, "ground_luminance": 0.40, "track_contrast": 0.03}  # the README's
    assert m.orchard == OrchardRule()
    assert m.tracks == TrackRule(contrast=chosen["track_contrast"])
    assert m.ground == GroundRule(luminance=chosen["ground_luminance"])
    assert m.threshold == chosen["threshold"] and 0.3 <= m.threshold <= 0.6


def test_the_rules_shape_the_obstacle_probability():
    from vinemap.traversability import obstacle_probability

    m = replace(load_traversability(), edge_radius=0)
    img = _field()
    _lattice(img, 200, 200, 800, 800, 6.0, 6.0)
    img[:, 900:920] = (240, 235, 225)  # a 5 m bright track beside the orchard
    pv = np.zeros(img.shape[:2], np.float32)
    with_rules = obstacle_probability(img, pv, replace(m, ground=None))
    without = obstacle_probability(img, pv, replace(m, orchard=None, tracks=None, ground=None))
    orchard, track = orchard_mask(img), track_mask(img)
    assert orchard[250:750, 250:750].all() and track[:, 905:915].all()
    assert (with_rules[orchard] == 1.0).all()
    assert (with_rules[track & ~orchard & (without < 0.98)] == 0.0).all()
    np.testing.assert_array_equal(with_rules[~orchard & ~track], without[~orchard & ~track])


def test_bright_ground_without_vineyard_evidence_is_freed_and_dark_crowns_are_kept():
    from vinemap.traversability import TraversabilityModel, TreeEnsemble, obstacle_probability

    # an ensemble of one leaf: every cell's probability is sigmoid(2) = 0.88 (an obstacle)
    ens = TreeEnsemble(feature=np.array([-1], np.int32), threshold=np.array([0.0]), left=np.array([-1], np.int32),
                       right=np.array([-1], np.int32), value=np.array([0.0]), roots=np.array([0], np.int32),
                       baseline=2.0)
    m = TraversabilityModel(ens, threshold=0.45, ground=GroundRule())
    img = np.full((400, 400, 3), 150, np.uint8)  # luminance 0.59: bright ground
    cv2.circle(img, (200, 200), 40, (40, 60, 30), -1)  # a dark crown, 20 m across
    pv = np.zeros((400, 400), np.float32)
    p = obstacle_probability(img, pv, m)
    assert (p[200, 200] > 0.85) and (p[190:210, 190:210] > 0.85).all()
    assert (p[:100] == 0).all() and (p[:, 300:] == 0).all()
    # with vineyard evidence (the SVM's 15 m mean >= 0.5) the same bright ground stays an obstacle
    p2 = obstacle_probability(img, np.full((400, 400), 0.9, np.float32), m)
    assert (p2 > 0.85).all()
    # and without the rule nothing is freed
    assert (obstacle_probability(img, pv, replace(m, ground=None)) > 0.85).all()


def _flat_model(**rules):
    """A stage whose ensemble is one leaf: every cell's obstacle probability is sigmoid(2) = 0.88."""
    from vinemap.traversability import TraversabilityModel, TreeEnsemble

    ens = TreeEnsemble(feature=np.array([-1], np.int32), threshold=np.array([0.0]), left=np.array([-1], np.int32),
                       right=np.array([-1], np.int32), value=np.array([0.0]), roots=np.array([0], np.int32),
                       baseline=2.0)
    return TraversabilityModel(ens, threshold=0.45, **rules)


def _track_image():
    rng = np.random.default_rng(0)
    img = np.empty((600, 600, 3), np.uint8)
    img[:] = (120, 110, 80)
    img = np.clip(img.astype(int) + rng.integers(-8, 9, (600, 600, 1)), 0, 255).astype(np.uint8)
    img[:, 280:300] = (215, 205, 185)  # a 5 m track, north-south
    return img


def test_the_track_rule_frees_a_track_only_below_keep_above():
    from vinemap.traversability import obstacle_probability

    img, pv = _track_image(), np.zeros((600, 600), np.float32)
    t = track_mask(img)
    assert t[:, 285:295].all() and not t[:, :250].any() and not t[:, 330:].any()
    cols = np.flatnonzero(t[300])
    assert abs((cols.min() + cols.max()) / 2 - 289.5) <= 2  # centred on the track (within 0.5 m)
    assert 24 <= cols.size <= 32  # its 5 m, grown by 1 m each side: 6-8 m
    p = obstacle_probability(img, pv, _flat_model(tracks=TrackRule()))
    assert (p[t] == 0).all() and np.allclose(p[~t], 0.8808, atol=1e-4)
    # where the stage is surer than keep_above, the track stays as it is
    p = obstacle_probability(img, pv, _flat_model(tracks=TrackRule(keep_above=0.5)))
    assert np.allclose(p, 0.8808, atol=1e-4)


def test_no_data_makes_no_track_beside_it():
    img = _field(600, 600)
    img[:, :300] = 0  # black no-data, with a straight edge
    valid = np.ones((600, 600), bool)
    valid[:, :300] = False
    assert track_mask(img)[:, 300:340].any()  # read as image, the soil beside the black is "bright"
    assert not track_mask(img, valid=valid).any()


def test_ground_rule_needs_both_no_vineyard_and_no_rows():
    from vinemap.traversability import obstacle_probability

    img = np.full((400, 400, 3), 150, np.uint8)  # bright ground, luminance 0.59
    pv = np.zeros((400, 400), np.float32)
    assert (obstacle_probability(img, pv, _flat_model(ground=GroundRule())) == 0).all()
    # no cell has a row share below 0 or a vineyard mean below 0: nothing is freed
    assert (obstacle_probability(img, pv, _flat_model(ground=GroundRule(max_rows=0.0))) > 0.85).all()
    assert (obstacle_probability(img, pv, _flat_model(ground=GroundRule(max_vineyard=0.0))) > 0.85).all()
    # the luminance threshold decides too
    assert (obstacle_probability(img, pv, _flat_model(ground=GroundRule(luminance=0.7))) > 0.85).all()
