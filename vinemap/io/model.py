"""Model files: arrays in a ``.npz`` plus JSON metadata; nothing executes on load.

Layout of a ``.npz`` model (a zip of ``.npy`` arrays, read with
``allow_pickle=False``):

``metadata``
    uint8 array holding UTF-8 JSON: ``format`` (``"vinemap-model"``),
    ``format_version``, ``descriptor``, ``windows``, ``classes``, ``gsd``
    (m/px), ``gamma``, ``smooth_sigma``, ``n_features``, ``info``
    (hyperparameters, training data, library versions) and ``sha256``, the
    checksum of the rest of the metadata (canonical JSON) and of the arrays
    below (name, dtype, shape and bytes, in order): editing any value, gamma
    or windows as much as the support vectors, is detected.
``support_vectors`` (S, D) float64, ``dual_coef`` (B, S) float64,
``intercept`` (B,) float64, ``sigmoid`` (B, 2) float64.

Every load validates the schema, the version, the shapes, the descriptor
length, the class names and the checksum, and raises
:class:`~vinemap.errors.ModelError` naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import zipfile
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ModelError, ModelNotFoundError
from ..errors import finite as _finite
from ..model import CLASS_SETS, SegmentationModel, SVMArrays
from ..photometric import QUANTILES
from .atomic import write_files_atomically

__all__ = ["save_model", "load_model", "model_bytes", "default_model_path", "FORMAT", "FORMAT_VERSION"]

FORMAT = "vinemap-model"
FORMAT_VERSION = 2  # 2: the checksum covers the metadata too (1 covered the arrays only)
ARRAYS = ("support_vectors", "dual_coef", "intercept", "sigmoid")
#: largest array a model file may hold, uncompressed (checked from the zip directory before reading): the
#: shipped models' largest is 6.7 MB (1768 support vectors x 472 bins); 64 MiB allows ~17 000 of them
MAX_MEMBER_BYTES = 64 << 20
DEFAULT_MODELS = {2: "vineyard-2class.npz", 4: "vineyard-4class.npz"}


def default_model_path(n_classes: int = 2) -> Path:
    """Path of a shipped default model (2 or 4 classes)."""
    return Path(str(resources.files("vinemap") / "data" / DEFAULT_MODELS[n_classes]))


#: the largest RBF gamma a model may have: the trained models' is ~35 (exp(-gamma * d2) of histograms)
MAX_GAMMA = 1e6


def checksum(arrays: dict[str, np.ndarray], meta: dict | None = None, names: tuple[str, ...] = ARRAYS) -> str:
    """SHA-256 of the metadata (every key but ``sha256``, canonical JSON) and of the arrays ``names``."""
    h = hashlib.sha256()
    if meta is not None:
        rest = {k: v for k, v in meta.items() if k != "sha256"}
        h.update(json.dumps(rest, sort_keys=True, separators=(",", ":"), allow_nan=False).encode())
        h.update(b"\n")
    for name in names:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}\n".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def npz_bytes(meta: dict, arrays: dict[str, np.ndarray]) -> bytes:
    """Deterministic ``.npz`` bytes (fixed zip timestamps): ``metadata`` (UTF-8 JSON as uint8) and the arrays."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        members = {"metadata": np.frombuffer(json.dumps(meta, indent=1, sort_keys=True).encode(), np.uint8)}
        members.update(arrays)
        for name, arr in members.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(2020, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.save(b, arr, allow_pickle=False)
            zf.writestr(info, b.getvalue())
    return buf.getvalue()


def model_bytes(model: SegmentationModel) -> bytes:
    """The ``.npz`` bytes of a model (deterministic: fixed zip timestamps)."""
    svm = model.svm
    arrays = {
        "support_vectors": np.asarray(svm.support_vectors, np.float64),
        "dual_coef": np.asarray(svm.dual_coef, np.float64),
        "intercept": np.asarray(svm.intercept, np.float64),
        "sigmoid": np.asarray(svm.sigmoid, np.float64),
    }
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "descriptor": model.descriptor,
        "windows": list(model.windows),
        "classes": list(model.classes),
        "gsd": model.gsd,
        "gamma": svm.gamma,
        "smooth_sigma": model.smooth_sigma,
        "n_features": int(svm.support_vectors.shape[1]),
        "info": model.info,
    }
    if model.photometric is not None:
        meta["photometric"] = [list(row) for row in model.photometric]
    meta["sha256"] = checksum(arrays, meta)
    return npz_bytes(meta, arrays)


def save_model(model: SegmentationModel, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write a model file atomically."""
    return write_files_atomically([(path, model_bytes(model))], overwrite=overwrite)[0]


def _fail(path, msg):
    raise ModelError(f"{path}: {msg}")


def _what_file(path: Path) -> str | None:
    """What a file that should be a model is, when its first bytes say (a map YAML, an image)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(512)
    except OSError:
        return None
    for sig, kind in ((b"\x89PNG", "a PNG image"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
                      (b"\xff\xd8\xff", "a JPEG image"), (b"P5", "a PGM image (a map's?)")):
        if head.startswith(sig):
            return kind
    text = head.decode("utf-8", "replace")
    if "image:" in text and ("resolution:" in text or "origin:" in text):
        return "a map YAML file"
    return None


def load_model(path: str | os.PathLike | None = None, *, n_classes: int = 2) -> SegmentationModel:
    """Load and validate a model file (the shipped default when ``path`` is None).

    A bare name of a shipped model (``vineyard-2class``, ``vineyard-4class``)
    that is not a file in the current folder loads the shipped model.

    Raises
    ------
    ModelNotFoundError
        No such file.
    ModelError
        Not a model file, truncated, edited (checksum), another format
        version, or inconsistent arrays.
    """
    path = Path(path) if path is not None else default_model_path(n_classes)
    if not path.is_file():
        shipped = {Path(v).stem: k for k, v in DEFAULT_MODELS.items()}
        if path.parent == Path(".") and path.stem in shipped and path.suffix in ("", ".npz"):
            path = default_model_path(shipped[path.stem])  # a shipped model by name: vineyard-4class
        else:
            raise ModelNotFoundError(f"{path}: no such model file (shipped models: "
                                     f"{', '.join(sorted(shipped))})")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            for n in ("metadata",) + ARRAYS:
                if f"{n}.npy" not in names:
                    _fail(path, f"not a vinemap model (missing '{n}')")
            for zi in zf.infolist():
                if zi.file_size > MAX_MEMBER_BYTES:
                    _fail(path, f"member {zi.filename} is too large ({zi.file_size} bytes)")
            data = {}
            for n in ("metadata",) + ARRAYS:
                with zf.open(f"{n}.npy") as fh:
                    data[n] = np.load(io.BytesIO(fh.read()), allow_pickle=False)
    except ModelError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, zipfile.LargeZipFile) as exc:
        kind = _what_file(path)
        if kind:
            _fail(path, f"this is {kind}, not a model file (a vinemap .npz: vineyard-2class, vineyard-4class or "
                        f"one from vinemap train)")
        _fail(path, f"not a readable model file (truncated or corrupt: {type(exc).__name__})")
    try:
        meta = json.loads(data["metadata"].tobytes().decode())
    except (UnicodeDecodeError, json.JSONDecodeError):
        _fail(path, "model metadata is not valid JSON")
    except RecursionError:
        _fail(path, "model metadata is nested too deeply to be a vinemap model")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        _fail(path, "not a vinemap model file")
    version = meta.get("format_version")
    if type(version) is not int or version != FORMAT_VERSION:
        hint = (" (version 1 files leave their metadata outside the checksum)" if version == 1 and type(version) is int
                else "")
        _fail(path, f"model format version {version!r} is not supported (this vinemap reads version "
                    f"{FORMAT_VERSION}){hint}; retrain the model or upgrade vinemap")
    required = {"descriptor": str, "windows": list, "classes": list, "gsd": (int, float), "gamma": (int, float),
                "smooth_sigma": (int, float), "n_features": int, "info": dict, "sha256": str}
    for key, typ in required.items():
        if key not in meta:
            _fail(path, f"model metadata lacks '{key}'")
        if not isinstance(meta[key], typ) or isinstance(meta[key], bool):
            _fail(path, f"model metadata '{key}' has the wrong type")
    arrays = {n: data[n] for n in ARRAYS}
    for n, a in arrays.items():
        if a.dtype != np.float64:
            _fail(path, f"array '{n}' has dtype {a.dtype}, expected float64")
        if not np.all(np.isfinite(a)):
            _fail(path, f"array '{n}' holds non-finite values")
    try:
        expected = checksum(arrays, meta)
    except (TypeError, ValueError):  # NaN or infinity in the metadata: not something vinemap wrote
        _fail(path, "model metadata holds values JSON cannot represent (NaN, infinity)")
    if expected != meta["sha256"]:
        _fail(path, "checksum mismatch: the model file (its arrays or its metadata) has been edited or corrupted")
    if not all(isinstance(w, int) and not isinstance(w, bool) and 3 <= w <= 1024 for w in meta["windows"]) \
            or not meta["windows"]:
        _fail(path, f"model windows {meta['windows']!r} must be whole numbers of pixels in 3..1024")
    if not (_finite(meta["smooth_sigma"]) and 0 <= meta["smooth_sigma"] <= 64):
        _fail(path, f"model smooth_sigma {meta['smooth_sigma']!r} must be in 0..64 px")
    if not (_finite(meta["gsd"]) and 0 < meta["gsd"] <= 1000):
        _fail(path, f"model gsd {meta['gsd']!r} must be in (0, 1000] m/px")
    if not (_finite(meta["gamma"]) and 0 < meta["gamma"] <= MAX_GAMMA):
        _fail(path, f"model gamma {meta['gamma']!r} must be in (0, {MAX_GAMMA:g}]")
    if tuple(meta["classes"]) not in CLASS_SETS.values():
        _fail(path, f"unknown class names {meta['classes']}")
    if arrays["support_vectors"].ndim != 2 or arrays["support_vectors"].shape[1] != meta["n_features"]:
        _fail(path, f"support vectors have shape {arrays['support_vectors'].shape}, expected "
                    f"(S, {meta['n_features']})")
    photometric = meta.get("photometric")
    if photometric is not None and not (isinstance(photometric, list) and len(photometric) == len(QUANTILES) and all(
            isinstance(r, list) and len(r) == 3 and all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                       and _finite(v) for v in r) for r in photometric)):
        _fail(path, f"model metadata 'photometric' must be {len(QUANTILES)} list(s) of three finite numbers")
    svm = SVMArrays(arrays["support_vectors"], arrays["dual_coef"], arrays["intercept"], arrays["sigmoid"],
                    float(meta["gamma"]), len(meta["classes"]))
    try:
        return SegmentationModel(meta["descriptor"], tuple(int(w) for w in meta["windows"]), tuple(meta["classes"]),
                                 float(meta["gsd"]), svm, float(meta["smooth_sigma"]), meta["info"],
                                 None if photometric is None else tuple(tuple(r) for r in photometric))
    except ValueError as exc:
        _fail(path, f"inconsistent model: {exc}")
