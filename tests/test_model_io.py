import io
import json
import zipfile

import numpy as np
import pytest

from vinemap.errors import ModelError, ModelNotFoundError
from vinemap.io.model import checksum, load_model, model_bytes, save_model


def _members(path):
    with zipfile.ZipFile(path) as zf:
        return {n[:-4]: np.load(io.BytesIO(zf.read(n)), allow_pickle=True) for n in zf.namelist()}


def _write(path, members):
    with zipfile.ZipFile(path, "w") as zf:
        for name, arr in members.items():
            b = io.BytesIO()
            np.save(b, arr, allow_pickle=True)
            zf.writestr(f"{name}.npy", b.getvalue())


def _edit_meta(members, resign=False, **changes):
    """Edit metadata values; with ``resign`` also recompute the checksum (a consistent forgery)."""
    meta = json.loads(members["metadata"].tobytes())
    meta.update(changes)
    if resign:
        meta["sha256"] = checksum({k: members[k] for k in ("support_vectors", "dual_coef", "intercept", "sigmoid")},
                                   meta)
    members["metadata"] = np.frombuffer(json.dumps(meta).encode(), np.uint8)
    return members


def test_round_trip_and_deterministic_bytes(tmp_path, small_model):
    p = save_model(small_model, tmp_path / "m.npz")
    m = load_model(p)
    assert m.descriptor == small_model.descriptor and m.windows == small_model.windows
    assert m.classes == ("other", "vineyard") and m.gsd == small_model.gsd
    np.testing.assert_array_equal(m.svm.support_vectors, small_model.svm.support_vectors)
    np.testing.assert_array_equal(m.svm.sigmoid, small_model.svm.sigmoid)
    assert m.svm.gamma == small_model.svm.gamma
    assert m.info["hyperparameters"]["C"] == 10.0
    assert "scikit-learn" in m.info["versions"]
    assert model_bytes(small_model) == model_bytes(m) == p.read_bytes()


def test_no_overwrite(tmp_path, small_model):
    p = save_model(small_model, tmp_path / "m.npz")
    with pytest.raises(FileExistsError, match="pass --overwrite"):
        save_model(small_model, p)


def _bad_truncated(p):
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def _bad_text(p):
    p.write_text("this is not a model\n")


def _bad_edited(p):
    m = _members(p)
    m["dual_coef"] = m["dual_coef"] * 1.01
    _write(p, m)


def _bad_version(p):
    _write(p, _edit_meta(_members(p), format_version=99))


def _bad_length(p):
    m = _members(p)
    m["support_vectors"] = np.ascontiguousarray(m["support_vectors"][:, :-1])
    # a consistent file (checksum recomputed) whose vectors do not fit the descriptor
    _write(p, _edit_meta(m, resign=True, n_features=m["support_vectors"].shape[1]))


def _bad_classes(p):
    _write(p, _edit_meta(_members(p), resign=True, classes=["a", "b"]))


def _edited_gamma(p):
    _write(p, _edit_meta(_members(p), gamma=21.5))  # the test model has gamma 20


def _edited_windows(p):
    _write(p, _edit_meta(_members(p), windows=[64]))


def _edited_smoothing(p):
    _write(p, _edit_meta(_members(p), smooth_sigma=2.0))


def _version_true(p):
    _write(p, _edit_meta(_members(p), resign=True, format_version=True))


def _version_1(p):
    _write(p, _edit_meta(_members(p), resign=True, format_version=1))


def _huge_gamma(p):
    _write(p, _edit_meta(_members(p), resign=True, gamma=1e308))


def _bad_pickle(p):
    m = _members(p)
    m["intercept"] = np.array([object()], dtype=object)
    _write(p, m)


def _bad_missing_member(p):
    m = _members(p)
    del m["sigmoid"]
    _write(p, m)


def _bad_meta_type(p):
    _write(p, _edit_meta(_members(p), gsd="0.25"))


def _bad_deep_json(p):
    m = _members(p)
    m["metadata"] = np.frombuffer(("[" * 100_000 + "]" * 100_000).encode(), np.uint8)
    _write(p, m)


def _bad_huge_member(p):
    """A small file (zeros compress) whose support vectors would take 100 MB once read."""
    m = _members(p)
    m["support_vectors"] = np.zeros((27_000, 472))
    _write(p, m)


@pytest.mark.parametrize("corrupt,message", [
    (_bad_deep_json, "model metadata is nested too deeply"),
    (_bad_huge_member, r"member support_vectors.npy is too large \(101952128 bytes\)"),
    (_bad_truncated, "truncated or corrupt"),
    (_bad_text, "truncated or corrupt"),
    (_bad_edited, "checksum mismatch"),
    (_bad_version, "format version 99 is not supported"),
    (_bad_length, "inconsistent model: support vectors have shape"),
    (_bad_classes, "unknown class names"),
    (_edited_gamma, "checksum mismatch: the model file \\(its arrays or its metadata\\) has been edited"),
    (_edited_windows, "checksum mismatch"),
    (_edited_smoothing, "checksum mismatch"),
    (_version_true, "model format version True is not supported"),
    (_version_1, "version 1 files leave their metadata outside the checksum"),
    (_huge_gamma, "model gamma 1e\\+308 must be in \\(0, 1e\\+06\\]"),
    (_bad_pickle, "not a readable model file"),
    (_bad_missing_member, "missing 'sigmoid'"),
    (_bad_meta_type, "'gsd' has the wrong type"),
])
def test_bad_model_files(tmp_path, small_model, corrupt, message):
    p = save_model(small_model, tmp_path / "m.npz")
    corrupt(p)
    with pytest.raises(ModelError, match=message) as exc:
        load_model(p)
    assert str(p) in str(exc.value)


def test_missing_model(tmp_path):
    with pytest.raises(ModelNotFoundError, match="no such model file"):
        load_model(tmp_path / "nope.npz")


def test_shipped_models_by_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert load_model("vineyard-4class").classes == ("other", "vineyard", "trees", "road")
    assert load_model("vineyard-2class.npz").classes == ("other", "vineyard")
    with pytest.raises(ModelNotFoundError, match="shipped models: vineyard-2class, vineyard-4class"):
        load_model("vineyard-3class")
