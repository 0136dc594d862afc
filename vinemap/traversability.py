"""The default map: what a ground robot must not drive into (vines, trees), from the SVM and image cues.

The SVM on hLBP colour descriptors gives every pixel a vineyard probability
over a 12 m window.  That window is too wide for a map's edges (a 4 m track
between two vineyards sits in windows that are mostly vineyard) and the
2-class SVM knows nothing of trees.  This stage fuses, on a grid of
``cell`` x ``cell`` pixels (1 m at 0.25 m/px):

- the SVM's vineyard probability (unsmoothed) and its means over 5 and 15 m;
- local colour and brightness: means of luminance, greenness and chroma over
  1.5, 3.5 and 10.5 m, luminance over 15.5 and 30.5 m, greenness over 30.5 m,
  local contrast over 2.5 m;
- dark-plant cues: the share of pixels darker than their 15.5 m background
  over 2.5, 6.5 and 15.5 m, and of those in blobs that survive an opening
  with a 2.5 m disk (tree crowns, not vine rows) over 2.5 and 6.5 m;
- band-pass texture energy over 3.5 and 8.5 m and a bright-ridge response;
- row periodicity: the 16 m cells whose 32 m window has a spectral peak at a
  vine-row period (2.2-4.4 m) or an orchard period (4.4-9 m), their share
  over 16.5 m, and the orientation coherence and energy of the band-passed
  image over 8.5 m;

with a gradient-boosted tree ensemble trained on the labelled tiles
(``scripts/train_default_models.py``: obstacle = vineyard, trees or
structures, free = road or other; every feature of a training tile comes from
an SVM that never saw that tile, and each tile is seen under two other lights
too, :func:`vinemap.photometric.augment`).  The stage reads the image as the
SVM model normalises it (:mod:`vinemap.photometric`).  The image cues are
computed on the image averaged 2 x 2; the obstacle probability is upsampled to the pixel grid, guided-filtered with the
image's luminance as the guide (17 x 17 px windows, so its edges move onto the
image's: boundary F at 2 m +0.03 by leave-one-tile-out).  Three geometric rules
then act on it: long straight bright strips are free (:mod:`vinemap.tracks`),
bright ground with no vineyard evidence is free (:class:`GroundRule`: tree
crowns are dark, so the map's tree edges follow them) and regular lattices of
tree crowns are occupied whole (:mod:`vinemap.orchards`); the result is
thresholded at the stage's threshold (chosen with the rules' settings, see
``scripts/map_eval.py``).  The
ensemble is stored as plain arrays (feature, threshold, children, leaf
values) and evaluated by a compiled kernel; nothing is unpickled.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .ensemble import ARRAYS, TreeEnsemble
from .errors import ModelError, ModelNotFoundError, finite, rule_from_mapping

if TYPE_CHECKING:
    from .orchards import OrchardRule
    from .structures import StructureRule
    from .tracks import TrackRule

__all__ = ["FEATURES", "TreeEnsemble", "TraversabilityModel", "GroundRule", "traversability_features",
           "obstacle_probability", "save_traversability", "load_traversability", "default_traversability_path"]

#: feature names, in the order of :func:`traversability_features`
FEATURES = (
    "p_vineyard", "p_vineyard_5m", "p_vineyard_15m", "dark15.5", "green30.5", "L30.5",
    "L1.5", "green1.5", "chroma1.5", "L3.5", "green3.5", "chroma3.5", "L10.5", "green10.5", "chroma10.5", "L15.5",
    "dark2.5", "dark6.5", "blob2.5", "blob6.5", "texture3.5", "texture8.5", "ridge", "std2.5",
    "rows_cell", "rows_share", "orchard_cell", "orchard_share", "coherence", "log_energy",
)

FORMAT = "vinemap-traversability"
#: 4: the structure rule (structures); 3: the track, bright-ground and orchard rules (tracks, ground,
#: orchard); 2: the edge-aware refinement (edge_radius, edge_eps); 1: none of them
FORMAT_VERSION = 4
DEFAULT_FILE = "traversability.npz"


def default_traversability_path() -> Path:
    from importlib import resources

    return Path(str(resources.files("vinemap") / "data" / DEFAULT_FILE))


# ------------------------------------------------------------------ features
def _box(a, k):
    return cv2.boxFilter(a, -1, (k, k), borderType=cv2.BORDER_REFLECT)


def _gauss(a, s):
    return cv2.GaussianBlur(a, (0, 0), s, borderType=cv2.BORDER_REFLECT)


def _down(a: np.ndarray, cell: int, shape: tuple[int, int]) -> np.ndarray:
    if cell == 1:
        return np.ascontiguousarray(a, np.float32)
    H, W = a.shape
    h, w = shape
    a = np.asarray(a, np.float32)
    if h * cell != H or w * cell != W:
        a = cv2.copyMakeBorder(a, 0, h * cell - H, 0, w * cell - W, cv2.BORDER_REPLICATE)
    return cv2.resize(a, (w, h), interpolation=cv2.INTER_AREA)  # whole-factor INTER_AREA: block means


def coarse_shape(shape: tuple[int, int], cell: int) -> tuple[int, int]:
    return -(-shape[0] // cell), -(-shape[1] // cell)


def traversability_features(image: np.ndarray, p_vineyard: np.ndarray, *, resolution: float = 0.25,
                            cell: int = 4) -> np.ndarray:
    """(len(FEATURES), h, w) float32 features on the grid of ``cell`` x ``cell`` pixel blocks.

    ``p_vineyard`` is the SVM's vineyard probability at full resolution (NaN
    where not valid); ``image`` is the RGB tile.  The image cues are computed
    on the image averaged 2 x 2 (window sizes below are in those pixels).
    """
    from .rows import RowOptions, periodic_windows

    img = np.asarray(image)
    H, W = img.shape[:2]
    shape = coarse_shape((H, W), cell)
    half = cell // 2 if cell % 2 == 0 else cell
    f = 2 if half != cell else 1  # the image cues' decimation
    h2, w2 = shape[0] * half, shape[1] * half
    big = img
    if (h2 * f, w2 * f) != (H, W):
        big = cv2.copyMakeBorder(img, 0, h2 * f - H, 0, w2 * f - W, cv2.BORDER_REPLICATE)
    small = cv2.resize(big, (w2, h2), interpolation=cv2.INTER_AREA) if f > 1 else big
    rgb = small.astype(np.float32) * np.float32(1 / 255)
    R, G, B = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    L = 0.299 * R + 0.587 * G + 0.114 * B
    green = G - 0.5 * (R + B)
    chroma = np.maximum(np.maximum(R, G), B) - np.minimum(np.minimum(R, G), B)
    del rgb, R, G, B

    def down(a):
        return _down(a, half, shape)

    # each feature goes straight into X and every intermediate is dropped as soon as it has served: a
    # block's features take about 40 bytes per pixel at their peak
    X = np.empty((len(FEATURES),) + shape, np.float32)
    n = 0

    def put(a):
        nonlocal n
        X[n] = a
        n += 1

    pv = np.nan_to_num(p_vineyard, nan=0.0).astype(np.float32, copy=False)
    pv = _down(pv, cell, shape)
    put(pv), put(_box(pv, 5)), put(_box(pv, 15))
    for k in (3, 7, 21):
        for a in (L, green, chroma):
            put(down(_box(a, k)))
    del chroma
    Lbg = _box(L, 31)
    put(down(Lbg))
    dark = (L < Lbg - np.float32(0.06)).astype(np.float32)
    del Lbg
    blob = cv2.morphologyEx(dark, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    for k in (5, 13):
        put(down(_box(dark, k)))
    for k in (5, 13):
        put(down(_box(blob, k)))
    del blob
    put(down(_box(dark, 31)))
    del dark
    put(down(_box(green, 61)))
    del green
    put(down(_box(L, 61)))
    band = _gauss(L, 0.75) - _gauss(L, 2.5)
    for k in (7, 17):
        # a float box sum of squares can come out a hair below 0 (running sums over a gap's zeros)
        put(down(np.sqrt(np.maximum(_box(band * band, k), np.float32(0.0)))))
    del band
    put(down(_gauss(L, 2.0) - _gauss(L, 6.0)))
    m1, m2 = _box(L, 5), _box(L * L, 5)
    put(down(np.sqrt(np.maximum(m2 - m1 * m1, 0))))
    del m1, m2
    grey = L * np.float32(255)
    for lo, hi in ((2.2, 4.4), (4.4, 9.0)):
        cells, _ = periodic_windows(grey, resolution * f, RowOptions(min_spacing=lo, max_spacing=hi))
        c = cells.astype(np.float32)
        del cells
        put(down(c)), put(down(_box(c, 33)))
        del c
    del grey
    b = _gauss(L, 1.0) - _gauss(L, 3.0)
    del L
    bx, by = cv2.Sobel(b, cv2.CV_32F, 1, 0), cv2.Sobel(b, cv2.CV_32F, 0, 1)
    del b
    jxx, jyy, jxy = _box(bx * bx, 17), _box(by * by, 17), _box(bx * by, 17)
    del bx, by
    tr = jxx + jyy
    put(down(np.sqrt((jxx - jyy) ** 2 + 4 * jxy ** 2) / (tr + np.float32(1e-6))))
    del jxx, jyy, jxy
    put(down(np.log(tr + np.float32(1e-6))))
    assert n == len(FEATURES)
    X[~np.isfinite(X)] = 0.0
    return X


# ------------------------------------------------------------------ model
@dataclass(frozen=True)
class GroundRule:
    """Bright ground with no vineyard evidence is free (tree crowns are dark: the map's tree edges follow them).

    A pixel is set free where its luminance (0-1, Gaussian-smoothed over ``smooth_m``) exceeds
    ``luminance`` (the luminance of the image as the SVM model normalises it, :mod:`vinemap.photometric`:
    relative to the raster's own bright ground, so another exposure moves it with the image), the SVM's
    15 m vineyard mean (feature ``p_vineyard_15m``) is below ``max_vineyard`` and the share of
    row-periodic cells over 16.5 m (``rows_share``) is below ``max_rows``.  On the held-out tiles,
    pixels the stage called obstacles without vineyard evidence had luminance 0.16-0.38 (10th-90th
    percentile) where labelled trees and 0.38-0.72 where labelled other land (scrub, bare soil between
    scattered crowns).
    """

    luminance: float = 0.40
    max_vineyard: float = 0.5
    max_rows: float = 0.4
    smooth_m: float = 0.5

    def __post_init__(self):
        for name in ("luminance", "max_vineyard", "max_rows", "smooth_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not finite(v) or not 0 <= v <= 1 \
                    or (name == "smooth_m" and v <= 0):
                raise ValueError(f"ground {name} == {v!r}, must be a number in " + ("(0, 1]" if name == "smooth_m"
                                                                                     else "[0, 1]"))

    def to_dict(self) -> dict:
        return {"luminance": self.luminance, "max_vineyard": self.max_vineyard, "max_rows": self.max_rows,
                "smooth_m": self.smooth_m}

    @classmethod
    def from_dict(cls, d: dict) -> "GroundRule":
        return rule_from_mapping(cls, d, "ground")


@dataclass(frozen=True)
class TraversabilityModel:
    """The fusion stage: a tree ensemble over :data:`FEATURES` on ``cell``-pixel blocks."""

    ensemble: TreeEnsemble
    cell: int = 4
    gsd: float = 0.25
    svm_sha256: str = ""  # :func:`svm_fingerprint` of the SVM model whose probabilities it was trained on
    threshold: float = 0.5  # obstacle probability at or above which a cell is occupied
    features: tuple[str, ...] = FEATURES
    info: dict = field(default_factory=dict)
    #: edge-aware refinement: the probability is guided-filtered (He et al.) with the image's luminance as
    #: the guide over (2 r + 1)^2 pixel windows, so its edges move onto the image's; 0: none
    edge_radius: int = 0
    edge_eps: float = 1e-3
    #: orchards (regular lattices of crowns, :mod:`vinemap.orchards`) are occupied whole; None: no such rule
    orchard: "OrchardRule | None" = None
    #: tracks (long straight bright strips, :mod:`vinemap.tracks`) are free; None: no such rule
    tracks: "TrackRule | None" = None
    #: bright ground without vineyard evidence is free (:class:`GroundRule`); None: no such rule
    ground: GroundRule | None = None
    #: structures (roofs, pools: :mod:`vinemap.structures`) are occupied whatever the other rules say; None:
    #: no such rule
    structures: "StructureRule | None" = None


def guided_filter(guide: np.ndarray, p: np.ndarray, radius: int, eps: float) -> np.ndarray:
    """He, Sun and Tang's guided filter: ``p`` smoothed where ``guide`` is flat, its edges kept where
    ``guide`` has them (box windows of ``2 radius + 1`` pixels, reflected at the borders)."""
    k = (2 * radius + 1, 2 * radius + 1)

    def box(a):
        return cv2.boxFilter(a, -1, k, borderType=cv2.BORDER_REFLECT)

    mi, mp = box(guide), box(p)
    a, d = box(guide * p), box(guide * guide)
    eps32 = np.float32(eps)
    for sl in _row_chunks(a.shape[0]):  # the same float32 operations, a strip at a time (cache-sized)
        a[sl] -= mi[sl] * mp[sl]
        d[sl] -= mi[sl] * mi[sl]
        d[sl] += eps32
        a[sl] /= d[sl]
        mp[sl] -= a[sl] * mi[sl]  # b
    del d, mi
    out, b = box(a), box(mp)
    del a, mp
    for sl in _row_chunks(out.shape[0]):
        out[sl] *= guide[sl]
        out[sl] += b[sl]
    return out


def _row_chunks(n: int, rows: int = 64):
    return [slice(r, r + rows) for r in range(0, n, rows)]


def _luminance(image: np.ndarray) -> np.ndarray:
    """(H, W) float32 luminance (0-1) of an RGB uint8 image, a strip of rows at a time."""
    H, W = image.shape[:2]
    L = np.empty((H, W), np.float32)
    for sl in _row_chunks(H):
        rgb = np.asarray(image[sl], np.float32)
        Ls = rgb[..., 0] * np.float32(0.299)
        Ls += rgb[..., 1] * np.float32(0.587)
        Ls += rgb[..., 2] * np.float32(0.114)
        Ls *= np.float32(1 / 255)
        L[sl] = Ls
    return L


def obstacle_probability(image: np.ndarray, p_vineyard: np.ndarray, model: TraversabilityModel, *,
                         resolution: float = 0.25, valid: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float32 probability that a pixel is an obstacle (vines, trees); NaN where not valid."""
    H, W = image.shape[:2]
    X = traversability_features(image, p_vineyard, resolution=resolution, cell=model.cell)
    F, h, w = X.shape
    p = model.ensemble.probability_columns(X.reshape(F, -1)).reshape(h, w)  # X's own (F, cells) layout: no copy
    c = model.cell
    ground_cells = None
    if model.ground is not None:
        g = model.ground
        ground_cells = ((X[FEATURES.index("p_vineyard_15m")] < np.float32(g.max_vineyard))
                        & (X[FEATURES.index("rows_share")] < np.float32(g.max_rows)))
    del X
    if c > 1:
        # cell centres -> pixel centres, bilinear
        up = cv2.resize(p, (w * c, h * c), interpolation=cv2.INTER_LINEAR)[:H, :W]
    else:
        up = p
    up = np.ascontiguousarray(up, np.float32)
    L = None
    if model.edge_radius > 0 or ground_cells is not None:
        L = _luminance(image)
    if model.edge_radius > 0:
        up = guided_filter(L, up, int(model.edge_radius), float(model.edge_eps))
        np.clip(up, np.float32(0), np.float32(1), out=up)
    if model.tracks is not None:
        from .tracks import track_mask

        tm = track_mask(image, model.tracks, resolution=resolution, valid=valid)
        up[tm & (up < np.float32(model.tracks.keep_above))] = 0.0
        del tm
    ensemble_obstacle = None
    if model.structures is not None:  # what the ensemble calls an obstacle, before the bright-ground rule
        ensemble_obstacle = up >= np.float32(model.threshold)
    if ground_cells is not None:
        bright = cv2.GaussianBlur(L, (0, 0), model.ground.smooth_m / resolution) > np.float32(model.ground.luminance)
        if c > 1:
            ground_cells = np.repeat(np.repeat(ground_cells, c, 0), c, 1)[:H, :W]
        up[bright & ground_cells] = 0.0
        del bright, ground_cells
    del L
    if model.orchard is not None:
        from .orchards import orchard_mask

        up[orchard_mask(image, model.orchard, resolution=resolution, valid=valid)] = 1.0
    if model.structures is not None:
        from .structures import structure_mask

        up[structure_mask(image, model.structures, resolution=resolution, obstacle=ensemble_obstacle,
                          valid=valid)] = 1.0
        del ensemble_obstacle
    if valid is not None:
        up[~valid] = np.nan
    return up


def _checksum(arrays: dict[str, np.ndarray], meta: dict) -> str:
    from .io.model import checksum

    return checksum(arrays, meta, ARRAYS)


_DTYPES = {"feature": np.int32, "threshold": np.float64, "left": np.int32, "right": np.int32,
           "value": np.float64, "roots": np.int32}


def traversability_bytes(model: TraversabilityModel) -> bytes:
    arrays = {k: np.ascontiguousarray(v, _DTYPES[k]) for k, v in model.ensemble.arrays().items()}
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "cell": int(model.cell), "gsd": float(model.gsd),
            "svm_sha256": model.svm_sha256, "threshold": float(model.threshold),
            "baseline": float(model.ensemble.baseline), "features": list(model.features), "info": model.info,
            "edge_radius": int(model.edge_radius), "edge_eps": float(model.edge_eps),
            "orchard": None if model.orchard is None else model.orchard.to_dict(),
            "tracks": None if model.tracks is None else model.tracks.to_dict(),
            "ground": None if model.ground is None else model.ground.to_dict()}
    if model.structures is not None:  # (files without the rule keep format 3's bytes)
        meta["structures"] = model.structures.to_dict()
    else:
        meta["format_version"] = 3
    meta["sha256"] = _checksum(arrays, meta)
    from .io.model import npz_bytes

    return npz_bytes(meta, arrays)


def save_traversability(model: TraversabilityModel, path, *, overwrite: bool = False) -> Path:
    from .io.atomic import write_files_atomically

    return write_files_atomically([(path, traversability_bytes(model))], overwrite=overwrite)[0]


MAX_MEMBER_BYTES = 64 << 20


def load_traversability(path=None) -> TraversabilityModel:
    """Load and validate a fusion-stage file (the shipped one when ``path`` is None); ModelError on any problem."""
    path = Path(path) if path is not None else default_traversability_path()
    if not path.is_file():
        raise ModelNotFoundError(f"{path}: no such traversability model file")

    def fail(msg):
        raise ModelError(f"{path}: {msg}")

    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            arrays = {}
            for n in ("metadata",) + ARRAYS:
                if f"{n}.npy" not in names:
                    fail(f"not a vinemap traversability model (no {n}.npy)")
                if zf.getinfo(f"{n}.npy").file_size > MAX_MEMBER_BYTES:
                    fail(f"{n}.npy is larger than {MAX_MEMBER_BYTES >> 20} MiB")
                arrays[n] = np.load(io.BytesIO(zf.read(f"{n}.npy")), allow_pickle=False)
    except ModelError:
        raise
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        fail(f"not a readable traversability model ({exc})")
    if not all(isinstance(a, np.ndarray) for a in arrays.values()):
        fail("a member is not a plain array")
    try:
        meta = json.loads(arrays.pop("metadata").tobytes().decode(), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        fail(f"metadata is not JSON ({exc})")
    try:
        return _from_loaded(meta, arrays, fail)
    except ModelError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
        fail(f"malformed metadata ({type(exc).__name__}: {exc})")


def _no_constant(name):
    raise ValueError(f"{name} is not allowed")


def _from_loaded(meta, arrays, fail) -> TraversabilityModel:
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        fail(f"not a {FORMAT} file")
    version = meta.get("format_version")
    if isinstance(version, bool) or version not in (1, 2, 3, FORMAT_VERSION):
        fail(f"format_version {version!r}, this vinemap reads 1 to {FORMAT_VERSION}")
    for k, dt in _DTYPES.items():
        if arrays[k].dtype != dt:
            fail(f"{k} has dtype {arrays[k].dtype}, expected {np.dtype(dt)}")
    if meta.get("sha256") != _checksum(arrays, meta):
        fail("checksum mismatch: the file was edited or damaged")
    if list(meta.get("features", [])) != list(FEATURES):
        fail("its features differ from this vinemap's")
    cell, thr = meta.get("cell"), meta.get("threshold")
    for key in ("baseline", "gsd"):
        v = meta.get(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not finite(v) or (key == "gsd" and v <= 0):
            fail(f"{key} == {v!r}, must be a finite number" + (" > 0" if key == "gsd" else ""))
    if isinstance(cell, bool) or not isinstance(cell, int) or not 1 <= cell <= 64:
        fail(f"cell == {cell!r}, must be an integer in 1..64")
    if not isinstance(thr, float) or not 0.0 < thr < 1.0:
        fail(f"threshold == {thr!r}, must be in (0, 1)")
    radius, eps = (meta.get("edge_radius"), meta.get("edge_eps")) if version >= 2 else (0, 1e-3)
    if isinstance(radius, bool) or not isinstance(radius, int) or not 0 <= radius <= 64:
        fail(f"edge_radius == {radius!r}, must be an integer in 0..64")
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not finite(eps) or eps <= 0:
        fail(f"edge_eps == {eps!r}, must be a finite number > 0")
    orchard = tracks = ground = structures = None
    if version >= 3:
        from .orchards import OrchardRule
        from .tracks import TrackRule

        try:
            if meta.get("orchard") is not None:
                orchard = OrchardRule.from_dict(meta["orchard"])
            if meta.get("tracks") is not None:
                tracks = TrackRule.from_dict(meta["tracks"])
            if meta.get("ground") is not None:
                ground = GroundRule.from_dict(meta["ground"])
            if version >= 4 and meta.get("structures") is not None:
                from .structures import StructureRule

                structures = StructureRule.from_dict(meta["structures"])
        except (TypeError, ValueError, OverflowError) as exc:
            fail(str(exc))
    ens = TreeEnsemble(baseline=float(meta["baseline"]), **arrays)
    try:
        ens.validate(len(FEATURES))
    except ValueError as exc:
        fail(str(exc))
    return TraversabilityModel(ens, cell, float(meta["gsd"]), str(meta.get("svm_sha256", "")), thr, FEATURES,
                               meta.get("info", {}), int(radius), float(eps), orchard, tracks, ground, structures)


# ------------------------------------------------------------------ training
#: the fusion recipe (chosen by leave-one-tile-out on the four training tiles; see the README)
RECIPE = {"cell": 4, "max_iter": 50, "max_depth": 6, "learning_rate": 0.2, "per_class": 10000, "threshold": 0.45,
          "seed": 0, "edge_radius": 8, "edge_eps": 1e-3, "orchard": True,
          "tracks": True, "ground": True}


def training_samples(image: np.ndarray, mask: np.ndarray, p_vineyard: np.ndarray, *, cell: int = 4,
                     per_class: int = 10000, rng: np.random.Generator | None = None,
                     resolution: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
    """Feature rows and mask labels of up to ``per_class`` labelled cells per class (a cell's label: its centre pixel)."""
    rng = rng or np.random.default_rng(0)
    X = traversability_features(image, p_vineyard, resolution=resolution, cell=cell)
    F, h, w = X.shape
    lab = np.full((h, w), 255, np.uint8)
    cy, cx = np.arange(h) * cell + cell // 2, np.arange(w) * cell + cell // 2
    inside_y, inside_x = cy < mask.shape[0], cx < mask.shape[1]
    lab[np.ix_(inside_y, inside_x)] = mask[np.ix_(cy[inside_y], cx[inside_x])]
    flat = lab.ravel()
    idx = []
    for c in range(5):  # other, vineyard, trees, road, structure
        where = np.flatnonzero(flat == c)
        if where.size:
            idx.append(rng.choice(where, min(where.size, per_class), replace=False))
    idx = np.sort(np.concatenate(idx)) if idx else np.zeros(0, np.int64)
    return X.reshape(F, -1)[:, idx].T.copy(), flat[idx].copy()


def fit_fusion(X: np.ndarray, labels: np.ndarray, *, recipe: dict | None = None, svm_sha256: str = "",
               info: dict | None = None) -> TraversabilityModel:
    """Fit the tree ensemble: obstacle = mask labels 1 (vineyard), 2 (trees) and 4 (structure); every class
    weighs the same."""
    from sklearn.ensemble import HistGradientBoostingClassifier

    r = dict(RECIPE, **(recipe or {}))
    from .evaluate import OBSTACLE_LABELS

    y = np.isin(labels, OBSTACLE_LABELS).astype(int)
    w = np.zeros(len(labels))
    for c in np.unique(labels):
        k = labels == c
        w[k] = 1.0 / k.sum()
    w *= len(labels) / w.sum()
    clf = HistGradientBoostingClassifier(max_iter=r["max_iter"], max_depth=r["max_depth"],
                                         learning_rate=r["learning_rate"], early_stopping=False,
                                         random_state=r["seed"]).fit(X, y, sample_weight=w)
    ens = TreeEnsemble.from_sklearn(clf)
    from .orchards import OrchardRule
    from .tracks import TrackRule

    from .structures import StructureRule

    orchard, tracks, ground = r.get("orchard"), r.get("tracks"), r.get("ground")
    structures = r.get("structures")
    structures = StructureRule() if structures is True else StructureRule.from_dict(structures) if structures else None
    ground = GroundRule() if ground is True else GroundRule.from_dict(ground) if ground else None
    orchard = OrchardRule() if orchard is True else OrchardRule.from_dict(orchard) if orchard else None
    tracks = TrackRule() if tracks is True else TrackRule.from_dict(tracks) if tracks else None
    return TraversabilityModel(ens, int(r["cell"]), 0.25, svm_sha256, float(r["threshold"]), FEATURES,
                               dict(info or {}, recipe=r, n_samples=int(len(y))), int(r["edge_radius"]),
                               float(r["edge_eps"]), orchard, tracks, ground, structures)


def svm_fingerprint(model) -> str:
    """SHA-256 of an SVM model's arrays: ties a fusion stage to the SVM it was trained on."""
    h = hashlib.sha256()
    svm = model.svm
    for a in (svm.support_vectors, svm.dual_coef, svm.intercept, svm.sigmoid):
        a = np.ascontiguousarray(a, np.float64)
        h.update(f"{a.shape}\n".encode())
        h.update(a.tobytes())
    h.update(json.dumps([float(svm.gamma), list(model.windows), list(model.classes), model.descriptor]).encode())
    if getattr(model, "photometric", None) is not None:  # (models before it hash as they did)
        h.update(json.dumps([list(r) for r in model.photometric]).encode())
    return h.hexdigest()
