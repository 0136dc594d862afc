"""The structure rule of the default map (vinemap.structures), on drawn images with known answers."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from vinemap.structures import StructureRule, structure_mask, structure_seeds
from vinemap.traversability import GroundRule, load_traversability, obstacle_probability, save_traversability

RES = 0.25
SOIL = (205, 180, 140)  # beige soil: chroma 0.25, no structure colour


def _ground(h=600, w=600, seed=0):
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.uint8)
    img[:] = SOIL
    return np.clip(img.astype(int) + rng.integers(-5, 6, (h, w, 1)), 0, 255).astype(np.uint8)


def _scene():
    """Soil with a red roof, a grey sheet roof and a pool (sharp edges: structures), and a chalky grey patch
    with soft edges and a tree's bluish shadow (not structures)."""
    img = _ground()
    img[40:80, 40:88] = (170, 80, 60)  # red tiles, 10 x 12 m
    img[40:100, 200:260] = (200, 200, 198)  # grey sheet metal, 15 x 15 m
    img[160:184, 60:100] = (90, 170, 200)  # a pool, 6 x 10 m
    chalk = np.zeros(img.shape[:2], np.float32)
    cv2.circle(chalk, (400, 400), 60, 1.0, -1)
    chalk = cv2.GaussianBlur(chalk, (0, 0), 30)[..., None]  # 15 m across, edges fading over ~10 m
    img = np.clip(img * (1 - chalk) + np.array([215, 214, 212]) * chalk, 0, 255).astype(np.uint8)
    cv2.circle(img, (150, 450), 20, (40, 50, 62), -1)  # a dark bluish shadow
    return img


def test_roofs_and_pools_are_structures_and_chalk_and_shadows_are_not():
    img = _scene()
    s = structure_seeds(img, StructureRule())
    assert s[44:76, 44:84].all() and s[44:96, 204:256].all() and s[164:180, 64:96].all()
    assert not s[300:500, 300:500].any()  # the chalky patch: grey, but no edge
    assert not s[420:480, 120:180].any()  # the shadow: bluish, but dark
    assert not s[300:, :100].any() and not s[:30].any()  # soil
    # a blob smaller than min_area or larger than max_area is not kept
    assert not structure_seeds(img, StructureRule(min_area=200.0, max_area=250.0))[44:76, 44:84].any()
    assert not structure_seeds(img, StructureRule(max_area=100.0))[44:96, 204:256].any()
    # nor a blob longer than max_side (a 12 m roof with max_side 11 m)
    assert not structure_seeds(img, StructureRule(max_side=11.0))[44:76, 44:84].any()


def test_structures_grow_only_into_what_the_ensemble_calls_an_obstacle():
    img = _scene()
    obstacle = np.zeros(img.shape[:2], bool)
    obstacle[30:90, 30:100] = True  # the ensemble's obstacle around the red roof
    m = structure_mask(img, StructureRule(grow_m=2.0), obstacle=obstacle)
    seeds = structure_seeds(img, StructureRule())
    assert (m >= seeds).all()
    assert m[33:87, 44:84].all() and m[44:76, 33:95].all()  # the roof and 2 m (8 px) around it
    assert not m[100:150, 30:100].any()  # not beyond it
    grown = m & ~seeds
    assert grown.any() and obstacle[grown].all()
    # with obstacle=None the blobs grow everywhere, by grow_m and no more
    free = structure_mask(img, StructureRule(grow_m=2.0))
    assert free[33:87, 44:84].all() and free[44:76, 33:95].all()
    assert not free[30, 64] and not free[40:80, 97].any() and not free[89, 40:88].any()


def test_no_data_makes_no_structure():
    img = _scene()
    valid = np.ones(img.shape[:2], bool)
    valid[:, :150] = False
    m = structure_mask(img, StructureRule(), valid=valid)
    assert not m[:, :150].any() and m[44:96, 204:256].all()


@pytest.mark.parametrize("kw, msg", [
    ({"edge": -1.0}, "structure edge == -1.0, must be a finite number >= 0"),
    ({"grow_m": float("nan")}, "structure grow_m == nan, must be a finite number >= 0"),
    ({"red_hue": 90.0}, "structure red_hue == 90.0, must be at most 60"),
    ({"min_area": 50.0, "max_area": 40.0}, "structure min_area must be less than max_area"),
    ({"max_side": 0.0}, "structure max_side == 0.0, must be > 0"),
    ({"edge": True}, "structure edge == True, must be a finite number >= 0"),
])
def test_bad_settings_are_refused(kw, msg):
    with pytest.raises(ValueError) as e:
        StructureRule(**kw)
    assert str(e.value) == msg


def test_the_rule_round_trips_and_older_files_have_none(tmp_path):
    from test_traversability import _model, _resave

    m = replace(_model(), structures=StructureRule(edge=0.08, grow_m=3.0))
    back = load_traversability(save_traversability(m, tmp_path / "t.npz"))
    assert back.structures == StructureRule(edge=0.08, grow_m=3.0)
    # a stage without the rule is written as format 3, byte for byte as before the rule existed
    plain = load_traversability(save_traversability(replace(m, structures=None), tmp_path / "p.npz"))
    assert plain.structures is None

    def as_v3(meta):
        meta.update(format_version=3)

    _resave(tmp_path / "t.npz", tmp_path / "v3.npz", edit_meta=as_v3)  # format 3 does not read the key
    assert load_traversability(tmp_path / "v3.npz").structures is None

    def bad(meta):
        meta["structures"]["edge"] = -2

    _resave(tmp_path / "t.npz", tmp_path / "bad.npz", edit_meta=bad)
    from vinemap.errors import ModelError

    with pytest.raises(ModelError, match="structure edge == -2, must be a finite number >= 0"):
        load_traversability(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="unknown structure rule key"):
        StructureRule.from_dict({"edge": 0.1, "height": 3})


def test_a_roof_on_bright_ground_is_occupied_though_the_ground_rule_frees_the_ground():
    from test_rules import _flat_model

    img = _scene()
    pv = np.zeros(img.shape[:2], np.float32)
    without = obstacle_probability(img, pv, _flat_model(ground=GroundRule()))
    assert (without[44:96, 204:256] == 0).all()  # a bright roof: freed as bright ground
    m = _flat_model(ground=GroundRule(), structures=StructureRule())
    p = obstacle_probability(img, pv, m)
    seeds = structure_seeds(img, StructureRule())
    assert (p[seeds] == 1.0).all()
    assert (p[44:96, 204:256] == 1.0).all() and (p[44:76, 44:84] == 1.0).all()
    np.testing.assert_array_equal(p[300:, 300:], without[300:, 300:])  # the chalk stays as it was


def test_the_shipped_stage_has_the_structure_rule():
    m = load_traversability()
    chosen = m.info["chosen"]["structures"]
    assert m.structures == (None if chosen is None else StructureRule.from_dict(chosen))
    assert m.structures is not None  # the README's figures are for a stage with the rule


def test_a_small_blob_reaches_no_farther_than_its_own_size():
    """Growth is min(grow_m, the square root of the blob's area): a 2 x 2 m speck grows 2 m, not 6."""
    img = _ground()
    img[200:208, 200:208] = (170, 80, 60)  # 2 x 2 m of red tiles (4 m²)
    img[300:340, 300:340] = (170, 80, 60)  # 10 x 10 m (100 m²)
    obstacle = np.ones(img.shape[:2], bool)
    m = structure_mask(img, StructureRule(grow_m=6.0), obstacle=obstacle)
    speck = np.flatnonzero(m[204, 150:260]) + 150
    assert 200 - 8 - 2 <= speck.min() <= 200 - 8 + 2 and 207 + 8 - 2 <= speck.max() <= 207 + 8 + 2  # 2 m = 8 px
    roof = np.flatnonzero(m[320, 250:400]) + 250
    assert 300 - 24 - 2 <= roof.min() <= 300 - 24 + 2 and 339 + 24 - 2 <= roof.max() <= 339 + 24 + 2  # 6 m
