"""The traversability stage: the tree ensemble, its file format, the features, the map scores and the CLI."""

from __future__ import annotations

import json
import zipfile

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from conftest import SAMPLE
from vinemap.cli import main
from vinemap.errors import ModelError, VinemapError
from vinemap.evaluate import boundary_f, score_map
from vinemap.traversability import (FEATURES, TraversabilityModel, TreeEnsemble, default_traversability_path,
                                    fit_fusion, load_traversability, save_traversability, svm_fingerprint,
                                    traversability_bytes, traversability_features)


def _fitted(n=2000, f=5, seed=0):
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, f)).astype(np.float32)
    y = ((X[:, 0] + 0.5 * X[:, 1] ** 2 - X[:, 2] * X[:, 3]) > 0.3).astype(int)
    return HistGradientBoostingClassifier(max_iter=30, max_depth=5, random_state=0).fit(X, y), X


def test_ensemble_matches_sklearn():
    clf, X = _fitted()
    ens = TreeEnsemble.from_sklearn(clf)
    ens.validate(X.shape[1])
    Xt = np.random.default_rng(1).normal(size=(5000, X.shape[1])).astype(np.float32)
    np.testing.assert_allclose(ens.decision(Xt), clf.decision_function(Xt), rtol=0, atol=1e-12)
    np.testing.assert_allclose(ens.probability(Xt), clf.predict_proba(Xt)[:, 1], atol=1e-6)


@pytest.mark.parametrize("which", ["shipped", "fitted"])
def test_level_by_level_kernel_gives_the_node_by_node_scores_to_the_bit(which):
    """The trees padded to one depth and scored level by level (float32 thresholds rounded down) reach the
    same leaves as the flat arrays, values at and beside the thresholds and NaN included, and sum them in
    the same order: the same float64 bits.  A chain too deep to pad takes the node-by-node kernel."""
    from vinemap.ensemble import _ensemble_kernel

    ens = load_traversability().ensemble if which == "shipped" else _model().ensemble
    assert ens._heap is not None
    rng = np.random.default_rng(3)
    M, F = 20000, len(FEATURES)
    X = rng.normal(0, 1, (M, F)).astype(np.float32)
    nodes = np.flatnonzero(ens.feature >= 0)
    pick = rng.choice(nodes, M)
    at = ens.threshold[pick].astype(np.float32)
    X[np.arange(M), ens.feature[pick]] = np.where(rng.random(M) < 0.5, at, np.nextafter(at, np.float32(np.inf)))
    X[rng.random((M, F)) < 0.02] = np.nan
    ref = _ensemble_kernel()(X, ens.feature, np.ascontiguousarray(ens.threshold, np.float64), ens.left, ens.right,
                             ens.value, ens.roots, float(ens.baseline))
    assert np.array_equal(ens.decision(X), ref)
    assert np.array_equal(ens.decision_columns(np.ascontiguousarray(X.T)), ref)
    n = 61  # a chain of 30 splits: 2^30 leaves once padded, so the flat kernel scores it
    feature, left, right = (np.full(n, -1, np.int32) for _ in range(3))
    for i in range(30):
        feature[2 * i], left[2 * i], right[2 * i] = i % F, 2 * i + 1, 2 * i + 2
    chain = TreeEnsemble(feature, np.zeros(n), left, right, np.arange(n, dtype=np.float64), np.array([0], np.int32),
                         0.5)
    assert chain._heap is None
    assert np.array_equal(chain.decision_columns(np.ascontiguousarray(X.T)),
                          _ensemble_kernel()(X, chain.feature, chain.threshold, chain.left, chain.right, chain.value,
                                             chain.roots, 0.5))


def _model():
    clf, _ = _fitted(f=len(FEATURES))
    return TraversabilityModel(TreeEnsemble.from_sklearn(clf), svm_sha256="ab" * 32, threshold=0.55,
                               info={"note": "test"})


def test_file_round_trip_is_exact(tmp_path):
    m = _model()
    p = save_traversability(m, tmp_path / "t.npz")
    back = load_traversability(p)
    for k, v in m.ensemble.arrays().items():
        np.testing.assert_array_equal(getattr(back.ensemble, k), v)
    assert back.ensemble.baseline == m.ensemble.baseline
    assert (back.cell, back.threshold, back.svm_sha256, back.info) == (4, 0.55, "ab" * 32, {"note": "test"})
    assert traversability_bytes(back) == p.read_bytes()  # deterministic bytes


def test_edge_refinement_round_trips_and_format_1_files_have_none(tmp_path):
    from dataclasses import replace

    m = replace(_model(), edge_radius=5, edge_eps=0.02)
    back = load_traversability(save_traversability(m, tmp_path / "t.npz"))
    assert (back.edge_radius, back.edge_eps) == (5, 0.02)

    def as_v1(meta):
        meta.update(format_version=1)
        del meta["edge_radius"], meta["edge_eps"]

    _resave(tmp_path / "t.npz", tmp_path / "v1.npz", edit_meta=as_v1)
    old = load_traversability(tmp_path / "v1.npz")
    assert old.edge_radius == 0 and old.threshold == 0.55


def test_guided_filter_known_values():
    from vinemap.traversability import guided_filter

    rng = np.random.default_rng(0)
    p = rng.random((60, 70), dtype=np.float32)
    box = lambda a: cv2.boxFilter(a, -1, (7, 7), borderType=cv2.BORDER_REFLECT)  # noqa: E731
    # a flat guide has no edges to keep: the output is the mean of the window means
    flat = np.full_like(p, 0.4)
    np.testing.assert_allclose(guided_filter(flat, p, 3, 1e-3), box(box(p)), atol=1e-5)
    # a step edge in the guide stays a step: p = the guide comes back (nearly) unchanged, where a box
    # mean of it would smear the step over the window
    step = np.zeros((60, 70), np.float32)
    step[:, 35:] = 1.0
    q = guided_filter(step, step.copy(), 3, 1e-3)
    assert np.abs(q - step).max() < 0.01 and np.abs(box(step) - step).max() > 0.4


def _rewrite(src, dst, edit):
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            zout.writestr(name, edit(name, data))


def test_edited_file_is_refused(tmp_path):
    import io

    p = save_traversability(_model(), tmp_path / "t.npz")

    def bump_threshold(name, data):
        if name != "threshold.npy":
            return data
        a = np.load(io.BytesIO(data))
        a[0] += 1.0
        b = io.BytesIO()
        np.save(b, a)
        return b.getvalue()

    _rewrite(p, tmp_path / "edited.npz", bump_threshold)
    with pytest.raises(ModelError, match="checksum mismatch"):
        load_traversability(tmp_path / "edited.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ModelError, match="not a readable traversability model"):
        load_traversability(tmp_path / "junk.npz")


def test_malformed_trees_are_refused():
    ens = _model().ensemble
    inner = int(np.flatnonzero(ens.feature >= 0)[1])
    left = ens.left.copy()
    left[inner] = inner  # a cycle
    bad = TreeEnsemble(ens.feature, ens.threshold, left, ens.right, ens.value, ens.roots, ens.baseline)
    with pytest.raises(ValueError, match="not after its parent"):
        bad.validate(len(FEATURES))
    feat = ens.feature.copy()
    feat[inner] = len(FEATURES)
    with pytest.raises(ValueError, match="split feature outside"):
        TreeEnsemble(feat, ens.threshold, ens.left, ens.right, ens.value, ens.roots, ens.baseline).validate(
            len(FEATURES))


def test_features_shape_and_cells():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (203, 130, 3), dtype=np.uint8)
    p = rng.random((203, 130)).astype(np.float32)
    p[:3] = np.nan
    X = traversability_features(img, p)
    assert X.shape == (len(FEATURES), 51, 33) and X.dtype == np.float32
    assert np.isfinite(X).all()
    # the first feature is the vineyard probability averaged over each 4 x 4 cell (NaN as 0)
    q = np.nan_to_num(p)
    assert X[0, 10, 7] == pytest.approx(q[40:44, 28:32].mean(), abs=1e-6)


def test_fit_fusion_learns_a_separable_cue():
    rng = np.random.default_rng(0)
    labels = rng.integers(0, 4, 4000).astype(np.uint8)
    X = rng.normal(size=(4000, len(FEATURES))).astype(np.float32)
    X[:, 5] += np.where(np.isin(labels, (1, 2)), 3.0, -3.0)
    m = fit_fusion(X, labels)
    p = m.ensemble.probability(X)
    assert ((p >= m.threshold) == np.isin(labels, (1, 2))).mean() > 0.99
    assert m.threshold == 0.45 and m.info["n_samples"] == 4000


def test_shipped_stage_is_bound_to_the_shipped_svm():
    from vinemap.io.model import load_model

    t = load_traversability()
    assert t.svm_sha256 == svm_fingerprint(load_model(None, n_classes=2))
    assert t.svm_sha256 != svm_fingerprint(load_model(None, n_classes=4))
    assert default_traversability_path().name == "traversability.npz"


def test_another_svm_is_refused():
    from vinemap.io.image import read_tile
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map

    with pytest.raises(VinemapError, match="trained on another SVM"):
        build_map(read_tile(SAMPLE), load_model(None, n_classes=4), MapOptions(), traversability=load_traversability())


# ------------------------------------------------------------------ map scores
def test_boundary_f_tolerance():
    t = np.zeros((30, 30), bool)
    t[:, 15:] = True
    lab = np.ones((30, 30), bool)
    # edges are the pixels on both sides of a boundary: 2 px wide
    for shift, tol, want in ((0, 0.5, 1.0), (3, 1, 0.0), (3, 2, 0.5), (3, 3, 1.0)):
        p = np.zeros((30, 30), bool)
        p[:, 15 + shift:] = True
        assert boundary_f(t, p, lab, tol)["f"] == want
    # edges against void are not edges
    lab[:, 14:16] = False
    assert boundary_f(t, t, lab, 1)["true_edge_px"] == 0


def test_score_map_counts_unknown_as_wrong():
    truth = np.array([[1, 1, 2, 2, 4, 4], [3, 3, 0, 0, 4, 4]], np.uint8)
    grid = np.array([[100, -1, 100, 0, 100, 0], [0, -1, -1, 0, -1, 100]], np.int8)
    s = score_map(grid, truth, resolution=0.25)
    assert (s["vineyard_occupied"], s["trees_occupied"], s["roads_free"], s["other_free"]) == (0.5, 0.5, 0.5, 0.5)
    assert s["structure_occupied"] == 0.5
    assert s["cells"] == {"vineyard": 2, "trees": 2, "structure": 4, "roads": 2, "other": 2}
    # no structure in the mask: no share, not a zero
    assert score_map(grid[:, :4], truth[:, :4], resolution=0.25)["structure_occupied"] is None
    with pytest.raises(ValueError, match="differs from the map"):
        score_map(grid[:1], truth, resolution=0.25)


# ------------------------------------------------------------------ CLI
def test_build_default_is_the_traversability_map(tmp_path):
    from vinemap.io.mapfile import map_files, read_map

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "t")])
    assert r.exit_code == 0, r.output
    assert map_files(tmp_path / "t" / "sample_tile.yaml")["obstacles"].is_file()
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "v"), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    assert "obstacles" not in map_files(tmp_path / "v" / "sample_tile.yaml")
    assert not any("obstacles" in p.name for p in (tmp_path / "v").iterdir())
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path / "m"), "--model", "vineyard-2class"])
    assert r.exit_code == 0, r.output
    t, v, m = (read_map(tmp_path / d / "sample_tile.yaml").grid for d in "tvm")
    np.testing.assert_array_equal(v, m)  # --vineyard-only == the shipped 2-class model's map
    assert (t == -1).sum() == 0 and (t != v).mean() > 0.01  # no unknown cells; another map


def test_vineyard_only_and_model_conflict(tmp_path):
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--vineyard-only", "--model",
                                  "vineyard-4class"])
    assert r.exit_code == 2 and "--vineyard-only" in r.output
    assert not any(tmp_path.iterdir())


def test_evaluate_json_has_the_map_scores():
    from conftest import SAMPLE_MASK

    r = CliRunner().invoke(main, ["evaluate", str(SAMPLE), str(SAMPLE_MASK), "--json", "--tolerance", "1.5"])
    assert r.exit_code == 0, r.output
    m = json.loads(r.output)["map"]
    for k in ("vineyard_occupied", "trees_occupied", "roads_free", "other_free", "boundary_f"):
        assert 0.0 <= m[k] <= 1.0
    assert m["structure_occupied"] is None and m["cells"]["structure"] == 0  # the sample crop has none
    assert m["tolerance_m"] == 1.5 and m["kind"] == "traversability"
    r = CliRunner().invoke(main, ["evaluate", str(SAMPLE), str(SAMPLE_MASK), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    assert "map (vineyard, unknown counted wrong)" in r.output


@pytest.mark.slow
@pytest.mark.realdata
def test_default_map_on_the_real_tiles_held_out(pnoa_dir, loto_cache, tmp_path):
    """The README's map table, the shipped settings' row: the whole recipe retrained without each tile (the
    threshold and rule settings the shipped stage was fitted with), then scored (``map_eval.py --no-nested``;
    the nested choice takes about 20 minutes and is the README's headline).

    The floors sit a little under the figures the README reports (the recipe is deterministic, so
    the run reproduces them on one machine); they catch a map that gets worse.
    """
    import subprocess
    import sys

    from conftest import ROOT

    out = tmp_path / "map.json"
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "map_eval.py"), "--cache", str(loto_cache),
                        "--no-baselines", "--no-nested", "--json", str(out)], capture_output=True, text=True,
                       env={**__import__("os").environ, "VINEMAP_DATA": str(pnoa_dir)})
    assert r.returncode == 0, r.stderr[-2000:]
    pooled = json.loads(out.read_text())["pooled"]["shipped-settings"]
    # the targets where they hold (the README reports 0.931, 0.876, 0.922, 0.939, 0.653, 0.550)
    assert pooled["vineyard_occupied"] >= 0.90
    assert pooled["trees_occupied"] >= 0.85  # 0.61 without the orchard rule
    assert pooled["roads_free"] >= 0.90  # 0.82 without the track and ground rules
    assert pooled["other_free"] >= 0.90
    assert pooled["boundary_f"] >= 0.65  # 0.55 without the rules
    assert pooled["structure_occupied"] >= 0.50  # 0.145 without the structure rule; the 0.90 not met


def _resave(src, dst, edit_meta=None, edit_arrays=None):
    """Rewrite a stage file with edited metadata / arrays and a *recomputed* checksum (a crafted file)."""
    import io

    from vinemap import traversability as tv

    with zipfile.ZipFile(src) as zf:
        arrays = {n[:-4]: np.load(io.BytesIO(zf.read(n))) for n in zf.namelist()}
    meta = json.loads(arrays.pop("metadata").tobytes())
    if edit_arrays:
        edit_arrays(arrays)
    if edit_meta:
        edit_meta(meta)
    try:
        meta["sha256"] = tv._checksum(arrays, meta)
    except (ValueError, TypeError):
        pass
    with zipfile.ZipFile(dst, "w") as zf:
        for name, arr in {"metadata": np.frombuffer(json.dumps(meta).encode(), np.uint8), **arrays}.items():
            b = io.BytesIO()
            np.save(b, arr)
            zf.writestr(f"{name}.npy", b.getvalue())


@pytest.mark.parametrize("edit, message", [
    (lambda m: m.pop("baseline"), "baseline == None"),
    (lambda m: m.update(baseline="x"), "baseline == 'x'"),
    (lambda m: m.update(gsd=float("nan")), "not JSON|gsd"),
    (lambda m: m.update(features=5), "features differ|malformed"),
    (lambda m: m.update(cell=True), "cell == True"),
    (lambda m: m.update(edge_radius=65), "edge_radius == 65, must be an integer in 0..64"),
    (lambda m: m.update(edge_radius=2.5), "edge_radius == 2.5"),
    (lambda m: m.update(edge_eps=0), "edge_eps == 0, must be a finite number > 0"),
    (lambda m: m.pop("edge_eps"), "edge_eps == None"),
    (lambda m: m.update(format_version=5), "format_version 5, this vinemap reads 1 to 4"),
    (lambda m: m.update(orchard={"spacing": [9, 4]}), "orchard spacing == \\[9, 4\\], must be two numbers"),
    (lambda m: m.update(orchard={"min_trees": 2}), "orchard min_trees == 2, must be an integer >= 5"),
    (lambda m: m.update(orchard={"colour": 1}), "unknown orchard rule key\\(s\\): colour"),
    (lambda m: m.update(orchard=[1]), "orchard rule must be a mapping, not list"),
    (lambda m: m.update(tracks={"length": -1}), "track length == -1, must be a finite number >= 0"),
    (lambda m: m.update(tracks={"min_width": 12}), "track widths must satisfy 0 < min_width < max_width"),
    (lambda m: m.update(tracks={"angles": 2}), "track angles == 2, must be an integer in 4..32"),
    (lambda m: m.update(tracks={"length": 1e12}), "track length == 1000000000000.0, must be at most 80"),
    (lambda m: m.update(tracks={"cell_m": 1e-9}), "track cell_m == 1e-09, must be at least 0.05"),
    (lambda m: m.update(orchard={"cover": 1e6}), "orchard cover == 1000000.0, must be at most 3"),
    (lambda m: m.update(orchard={"spacing": "ab"}), "orchard spacing == 'ab', must be two numbers"),
    (lambda m: m.update(orchard={"max_side": 10 ** 400}), "orchard max_side == 10+, must be a finite number > 0"),
    (lambda m: m.update(ground={"luminance": 10 ** 400}), "ground luminance == 10+, must be a number in"),
    (lambda m: m.update(baseline=10 ** 400), "baseline == 10+, must be a finite number"),
    (lambda m: m.update(ground={"luminance": 1.5}), "ground luminance == 1.5, must be a number in \\[0, 1\\]"),
    (lambda m: m.update(ground={"smooth_m": 0}), "ground smooth_m == 0, must be a number in \\(0, 1\\]"),
    (lambda m: m.update(ground={"shade": 1}), "unknown ground rule key\\(s\\): shade"),
])
def test_crafted_metadata_is_a_model_error(tmp_path, edit, message):
    p = save_traversability(_model(), tmp_path / "t.npz")
    _resave(p, tmp_path / "c.npz", edit_meta=edit)
    with pytest.raises(ModelError, match=message):
        load_traversability(tmp_path / "c.npz")


def test_a_tree_too_deep_is_refused(tmp_path):
    """A chain of 100 splits passes the shape checks; the depth limit refuses it before any cell is scored."""
    n = 201
    feature = np.full(n, -1, np.int32)
    left = np.full(n, -1, np.int32)
    right = np.full(n, -1, np.int32)
    for i in range(100):  # node 2i splits into leaf 2i+1 and node 2i+2
        feature[2 * i], left[2 * i], right[2 * i] = 0, 2 * i + 1, 2 * i + 2
    ens = TreeEnsemble(feature, np.zeros(n), left, right, np.zeros(n), np.array([0], np.int32), 0.0)
    with pytest.raises(ValueError, match="100 levels deep"):
        ens.validate(len(FEATURES))
    with pytest.raises(ValueError, match="X has shape"):
        _model().ensemble.decision(np.zeros((3, 2), np.float32))


def test_rows_on_a_resampled_tile_use_the_models_own_vineyard(tmp_path, monkeypatch):
    """At 0.5 m/px the row stage gets the same vineyard mask with and without the traversability map."""
    from PIL import Image

    from vinemap import rows as rows_mod
    from vinemap.io.image import read_tile
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map
    from vinemap.rows import RowOptions

    img = Image.open(SAMPLE).resize((400, 400), Image.BILINEAR)
    p = tmp_path / "half.png"
    img.save(p)
    p.with_suffix(".pgw").write_text("0.5\n0\n0\n-0.5\n419745.75\n4624015.5\n")
    seen = []
    real = rows_mod.detect_rows

    def spy(image, vineyard, grid, **kw):
        seen.append(vineyard.copy())
        return real(image, vineyard, grid, **kw)

    monkeypatch.setattr(rows_mod, "detect_rows", spy)
    tile, model = read_tile(p), load_model(None, n_classes=2)
    opts = RowOptions(min_spacing=2.2)
    build_map(tile, model, MapOptions(), rows=opts)
    build_map(tile, model, MapOptions(), rows=opts, traversability=load_traversability())
    np.testing.assert_array_equal(seen[0], seen[1])


def test_vineyard_thresholds_with_the_default_map_warn(tmp_path):
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--occupied-thresh", "0.8"])
    assert r.exit_code == 0, r.output
    t = load_traversability().threshold
    assert f"the default traversability map uses its stage's threshold ({t:g})" in r.output


def test_overwrite_with_another_kind_of_map_removes_its_pictures(tmp_path):
    from vinemap.io.mapfile import map_files

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--rows"])
    assert r.exit_code == 0, r.output
    old = map_files(tmp_path / "sample_tile.yaml")
    assert {"obstacles", "rows_geojson"} <= set(old) and all(p.is_file() for p in old.values())
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--vineyard-only", "--overwrite"])
    assert r.exit_code == 0, r.output
    new = map_files(tmp_path / "sample_tile.yaml")
    assert sorted(new) == ["classes", "image", "occupancy", "overlay", "vineyard"]
    # the superseded generation is gone: only the YAML and the files it names are left
    from conftest import map_folder_names

    assert sorted(p.name for p in tmp_path.iterdir()) == map_folder_names(tmp_path / "sample_tile.yaml")
