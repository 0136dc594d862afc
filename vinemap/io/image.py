"""Reading tiles and label masks (the only place images are decoded).

Supported tiles
---------------
* PNG / JPEG (Pillow): 8-bit RGB; RGBA (pixels with alpha 0 are no-data,
  other alpha values are ignored); palette images are expanded to RGB.
  Georeference from a world file beside the image (``.pgw`` / ``.jgw`` /
  ``.wld``, six lines ``a, d, b, e, c, f`` for the *centre* of the upper-left
  pixel) and its CRS from a ``.prj`` file (WKT or ``EPSG:code``), if present.
* GeoTIFF (rasterio): 3 or 4 bands of 8 bits; bands 1-3 are RGB and a 4th band
  is alpha only where GDAL says so (colour interpretation alpha), any other
  4th band (e.g. near-infrared) is ignored; the CRS
  and affine transform come from the file; pixels that GDAL's dataset mask
  marks as no-data (internal mask, alpha 0, or the ``nodata`` value in all
  bands) are masked, not classified.

Grayscale, 2-channel and 16-bit images are refused with a message saying how
to convert them.  Declared sizes above :data:`MAX_PIXELS` are refused before
any pixel is decoded (a decompression bomb must not exhaust memory).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ImageReadError, MaskError


__all__ = ["Tile", "GeoTiffRaster", "MosaicRaster", "read_tile", "open_raster", "read_mask", "MAX_PIXELS",
           "encode_png", "read_world_file", "read_prj_file", "mosaic_inputs", "mosaic_vrt"]

_MAX_PIXELS_WARNED: set = set()


def max_pixels() -> int:
    """VINEMAP_MAX_PIXELS as a whole number of pixels (default 400000000); a value that is not a finite
    positive number (``inf``, ``1e400``, ``nan``, ``abc``, ``-5``) is warned about, once, and the default used."""
    value = os.environ.get("VINEMAP_MAX_PIXELS", "400000000")
    try:
        n = int(float(value))
    except (ValueError, OverflowError):  # not a number, nan, inf, 1e400
        n = 0
    if n <= 0:
        if value not in _MAX_PIXELS_WARNED:  # once per value, not at every read of a map
            import logging

            _MAX_PIXELS_WARNED.add(value)
            shown = value if len(value) <= 40 else value[:20] + "..." + value[-8:]
            logging.getLogger("vinemap").warning(
                "VINEMAP_MAX_PIXELS=%r is not a finite positive number of pixels; using 400000000", shown)
        n = 400_000_000
    return n


#: largest raster accepted (pixels); 400 MP is a 20000 x 20000 orthophoto
MAX_PIXELS = max_pixels()
MASK_LABELS = (0, 1, 2, 3, 4, 255)
_TIFF = {".tif", ".tiff", ".gtiff"}


@dataclass(frozen=True)
class Tile:
    """An RGB tile with optional georeference.

    Attributes
    ----------
    image : (M, N, 3) uint8
    valid : (M, N) bool
        False for no-data pixels.
    transform : tuple of 6 float or None
        GDAL order ``(a, b, c, d, e, f)``: ``x = a*col + b*row + c``,
        ``y = d*col + e*row + f`` for a pixel's upper-left corner.
    crs : str or None
        e.g. ``'EPSG:25830'``.
    path : Path
    """

    image: np.ndarray
    valid: np.ndarray
    transform: tuple[float, ...] | None
    crs: str | None
    path: Path

    @property
    def gsd(self) -> float | None:
        """Ground sampling distance (m/px) when north-up and square, else None."""
        return _gsd(self.transform)

    @property
    def height(self) -> int:
        return self.image.shape[0]

    @property
    def width(self) -> int:
        return self.image.shape[1]

    def read_rows(self, r0: int, r1: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``r0 <= r < r1``: (RGB, valid)."""
        return self.image[r0:r1], self.valid[r0:r1]

    def read_window(self, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``r0 <= r < r1``, columns ``c0 <= c < c1``: (RGB, valid)."""
        return (np.ascontiguousarray(self.image[r0:r1, c0:c1]), np.ascontiguousarray(self.valid[r0:r1, c0:c1]))

    def spec(self):
        """None: a tile in memory is not reopened elsewhere (block tasks carry their windows)."""
        return None


def _gsd(transform) -> float | None:
    if transform is None:
        return None
    a, b, _, d, e, _ = transform
    if b != 0 or d != 0 or not math.isclose(abs(a), abs(e), rel_tol=1e-6):
        return None
    return abs(a)


class GeoTiffRaster:
    """An RGB GeoTIFF opened for reading in row strips (nothing is read up front).

    Has the same ``height``, ``width``, ``transform``, ``crs``, ``gsd``,
    ``path`` and ``read_rows`` as :class:`Tile`, so a raster larger than
    memory can stream through :func:`vinemap.segment.segment_strips`.
    Use as a context manager.
    """

    def __init__(self, path: Path, *, reproject: str | None = None):
        import rasterio

        self.path = path
        self._reproject = reproject
        self._src = self._ds = _open_geotiff(path, rasterio)
        if reproject is not None:
            self._ds = _warped(self._src, reproject, path)
        ds = self._ds
        t = ds.transform
        self.transform = (t.a, t.b, t.c, t.d, t.e, t.f) if not t.is_identity else None
        if self.transform is not None and (t.a == 0 or t.e == 0) and t.b == 0 and t.d == 0:
            self.close()
            raise ImageReadError(f"{path}: its georeference gives a pixel size of {t.a:g} x {t.e:g}; fix its "
                                 f"transform (gdal_edit.py -tr) or its world file")
        self.crs = ds.crs.to_string() if ds.crs else None
        self.height, self.width = ds.height, ds.width

    @property
    def gsd(self) -> float | None:
        return _gsd(self.transform)

    def read_rows(self, r0: int, r1: int) -> tuple[np.ndarray, np.ndarray]:
        return self.read_window(r0, r1, 0, self.width)

    def spec(self):
        """What reopens this raster in another process (a dask worker): ``("raster", path, reproject)``."""
        return ("raster", os.path.abspath(self.path), self._reproject)

    def read_window(self, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``r0 <= r < r1``, columns ``c0 <= c < c1``: (RGB, valid)."""
        from rasterio.windows import Window

        window = Window(c0, r0, c1 - c0, r1 - r0)
        try:
            # bands 1-3 are RGB; a 4th band is alpha only where GDAL says so, and GDAL's dataset mask
            # then holds it (with nodata values and internal masks); any other 4th band (NIR) is ignored
            data = self._ds.read(indexes=[1, 2, 3], window=window)
            mask = self._ds.dataset_mask(window=window) > 0
        except Exception as exc:  # truncated tiles fail only when their blocks are read
            problem = _vrt_source_problem(self.path, self._src)
            if problem:
                raise ImageReadError(problem) from None
            raise ImageReadError(f"{self.path}: corrupt or truncated GeoTIFF (rows {r0}-{r1}, columns {c0}-{c1}: "
                                 f"{type(exc).__name__})") from None
        return np.ascontiguousarray(np.moveaxis(data, 0, -1)), mask

    def close(self) -> None:
        if self._ds is not self._src:
            self._ds.close()
        self._src.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def _warped(ds, target: str, path: Path):
    """``ds`` reprojected on the fly to ``target`` (GDAL's warper, bilinear), square pixels of the size GDAL
    picks for it; pixels outside the source are no-data."""
    from rasterio.enums import Resampling
    from rasterio.vrt import WarpedVRT
    from rasterio.warp import calculate_default_transform

    if ds.crs is None:
        raise ImageReadError(f"{path}: --reproject needs the raster's own CRS, and it names none")
    with warnings.catch_warnings():  # affine's matmul deprecation, raised inside rasterio
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        t, _, _ = calculate_default_transform(ds.crs, target, ds.width, ds.height, *ds.bounds)
        res = abs(t.a)
        t, w, h = calculate_default_transform(ds.crs, target, ds.width, ds.height, *ds.bounds,
                                              resolution=(res, res))
    _check_size(path, w, h)
    from rasterio.enums import ColorInterp

    # pixels outside the source's footprint must come back as no-data, not as valid black: a source without
    # an alpha band or a nodata value gets an alpha band from the warper
    has_mask = ds.nodata is not None or ColorInterp.alpha in ds.colorinterp
    return WarpedVRT(ds, crs=target, transform=t, width=w, height=h, resampling=Resampling.bilinear,
                     add_alpha=not has_mask)


def _vrt_source_problem(path, ds) -> str | None:
    """What is wrong with a VRT whose pixels cannot be read: a source file that is missing or unreadable
    (GDAL opens a VRT without its sources and fails only when pixels are read); None for other rasters."""
    if getattr(ds, "driver", None) != "VRT":
        return None
    sources = [f for f in (getattr(ds, "files", None) or [])[1:] if isinstance(f, str)]
    missing = [f for f in sources if not os.path.exists(f)]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        return f"{path}: its source {missing[0]}{more} is missing: no such file"
    unreadable = [f for f in sources if not os.access(f, os.R_OK)]
    if unreadable:
        return f"{path}: its source {unreadable[0]} cannot be read (permission denied)"
    return f"{path}: a source of this VRT cannot be read (corrupt or truncated)"


def _open_geotiff(path: Path, rasterio):
    import warnings

    from rasterio.errors import NotGeoreferencedWarning, RasterioIOError

    try:
        with warnings.catch_warnings():
            # a plain TIFF: vinemap says so itself, once, in its own words
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            ds = rasterio.open(path)
    except RasterioIOError as exc:
        if "No such file" in str(exc):
            raise ImageReadError(f"{path}: no such file") from None
        raise ImageReadError(f"{path}: corrupt or truncated GeoTIFF (GDAL cannot read it)") from None
    except Exception as exc:  # rasterio raises a zoo of CPLE_* errors on corrupt files
        raise ImageReadError(f"{path}: corrupt or truncated GeoTIFF ({type(exc).__name__})") from None
    try:
        _check_size(path, ds.width, ds.height)
        if ds.count not in (3, 4):
            raise ImageReadError(f"{path}: {ds.count}-band raster; vinemap needs 3 (RGB) or 4 (RGBA) bands")
        dtypes = set(ds.dtypes)
        if dtypes != {"uint8"}:
            raise ImageReadError(f"{path}: band type {sorted(dtypes)} is not supported; convert to 8-bit RGB")
    except BaseException:
        ds.close()
        raise
    return ds


def _check_size(path, width, height):
    if width <= 0 or height <= 0:
        raise ImageReadError(f"{path}: image has no pixels ({width}x{height})")
    if width * height > MAX_PIXELS:
        raise ImageReadError(
            f"{path}: declared size {width}x{height} px exceeds the limit of {MAX_PIXELS} pixels "
            f"(set VINEMAP_MAX_PIXELS to raise it)"
        )


def read_world_file(path: Path) -> tuple[float, ...] | None:
    """GDAL-order transform from a world file beside ``path``, or None."""
    ext = path.suffix.lower()
    candidates = {".png": [".pgw", ".pngw"], ".jpg": [".jgw", ".jpgw"], ".jpeg": [".jgw", ".jpegw"]}.get(ext, [])
    candidates = candidates + [".wld"]
    for suffix in candidates:
        for cand in (path.with_suffix(suffix), path.with_suffix(suffix.upper())):
            if cand.is_file():
                try:
                    vals = [float(v) for v in cand.read_text().split()]
                except (ValueError, UnicodeDecodeError):
                    raise ImageReadError(f"{cand}: world file must hold 6 numbers") from None
                if len(vals) != 6 or not all(map(math.isfinite, vals)):
                    raise ImageReadError(f"{cand}: world file must hold 6 finite numbers, got {len(vals)}")
                a, d, b, e, cx, cy = vals
                if (a == 0 or e == 0) and b == 0 and d == 0:
                    raise ImageReadError(f"{cand}: world file gives a pixel size of {a:g} x {e:g}; fix it, or "
                                         f"remove it and pass --resolution and --origin")
                # world file gives the centre of the upper-left pixel
                return (a, b, cx - a / 2 - b / 2, d, e, cy - d / 2 - e / 2)
    return None


def read_prj_file(path: Path) -> str | None:
    """CRS from a ``.prj`` sidecar (WKT or an ``EPSG:`` code) beside ``path``, or None."""
    prj = path.with_suffix(".prj")
    if not prj.is_file():
        return None
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    try:
        return CRS.from_user_input(prj.read_text().strip()).to_string()
    except (CRSError, UnicodeDecodeError, ValueError):
        raise ImageReadError(f"{prj}: not a valid CRS (expected WKT or 'EPSG:<code>')") from None


def _what_it_is(path: Path) -> str:
    """A hint for a file that is not an image: a map YAML, a model, or just not a tile."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return ""
    import re

    text = head.decode("utf-8", "replace")
    if re.search(r"^image\s*:", text, re.M) and re.search(r"^(resolution|origin)\s*:", text, re.M):
        return ": this is a map YAML file; pass the tile (GeoTIFF, PNG or JPEG) the map was built from"
    if head.startswith(b"PK\x03\x04"):
        return ": this is a ZIP archive (a .npz model?); pass a tile (GeoTIFF, PNG or JPEG)"
    return " (expected an RGB GeoTIFF, PNG or JPEG tile)"


def _png_bit_depth(path: Path) -> int | None:
    """The bit depth in a PNG's IHDR chunk (Pillow reduces 16-bit RGB to 8 bits without saying so)."""
    with open(path, "rb") as f:
        head = f.read(26)
    if len(head) < 26 or head[:8] != b"\x89PNG\r\n\x1a\n" or head[12:16] != b"IHDR":
        return None
    return head[24]


def _read_pillow(path: Path):
    from PIL import Image, UnidentifiedImageError

    limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # vinemap checks the declared size itself, before decoding
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(path) as im:
                _check_size(path, *im.size)
                mode = im.mode
                if mode == "P":
                    im = im.convert("RGBA" if "transparency" in im.info else "RGB")
                    mode = im.mode
                if im.format == "PNG" and _png_bit_depth(path) == 16:
                    raise ImageReadError(f"{path}: 16-bit PNG; vinemap reads 8-bit RGB and does not guess how to "
                                         f"rescale 16 bits: convert it (e.g. gdal_translate -ot Byte -scale)")
                if mode in ("I;16", "I;16B", "I;16L", "I", "F") or mode.startswith("I;16"):
                    raise ImageReadError(f"{path}: {mode} images (16-bit or float) are not supported; "
                                         f"convert the tile to 8-bit RGB")
                if mode in ("L", "1", "LA"):
                    raise ImageReadError(f"{path}: grayscale image ({mode}); vinemap needs colour: "
                                         f"an 8-bit RGB tile")
                if mode not in ("RGB", "RGBA"):
                    raise ImageReadError(f"{path}: unsupported image mode {mode}; convert to 8-bit RGB")
                im.load()
                arr = np.asarray(im)
    except ImageReadError:
        raise
    except FileNotFoundError:
        raise ImageReadError(f"{path}: no such file") from None
    except UnidentifiedImageError:
        raise ImageReadError(f"{path}: not a readable image{_what_it_is(path)}") from None
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as exc:
        raise ImageReadError(f"{path}: not a readable image ({type(exc).__name__})") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise ImageReadError(f"{path}: corrupt or truncated image ({exc})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    if arr.shape[-1] == 4:
        valid = arr[..., 3] > 0
        arr = arr[..., :3]
    else:
        valid = np.ones(arr.shape[:2], bool)
    return np.ascontiguousarray(arr, np.uint8), valid


def _read_geotiff(path: Path):
    with GeoTiffRaster(path) as r:
        image, valid = r.read_rows(0, r.height)
        return image, valid, r.transform, r.crs


def _is_vrt(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            head = fh.read(512).lstrip()
    except OSError:
        return False
    return head.startswith(b"<VRTDataset")


def _check_file(path: Path) -> bool:
    """Basic checks; True when the file is read by GDAL (a TIFF or a VRT), False for Pillow (PNG/JPEG)."""
    if not path.exists():
        raise ImageReadError(f"{path}: no such file")
    if path.is_dir():
        raise ImageReadError(f"{path}: is a folder, not an image")
    if path.stat().st_size == 0:
        raise ImageReadError(f"{path}: empty file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    is_tiff = magic in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")
    if not is_tiff and path.suffix.lower() in _TIFF:
        raise ImageReadError(f"{path}: not a TIFF file (bad signature)")
    return is_tiff or _is_vrt(path)


def read_tile(path: str | os.PathLike) -> Tile:
    """Read an RGB tile (PNG, JPEG or GeoTIFF) and its georeference.

    Raises
    ------
    ImageReadError
        Missing, empty, corrupt or unsupported file, with the path and reason.
    """
    path = Path(path)
    if _check_file(path):
        image, valid, transform, crs = _read_geotiff(path)
    else:
        image, valid = _read_pillow(path)
        transform, crs = read_world_file(path), read_prj_file(path)
    return Tile(image, valid, transform, crs, path)


def open_spec(spec):
    """Reopen a raster from its ``spec()`` (in a dask worker: the paths must be readable there)."""
    kind = spec[0]
    if kind == "raster":
        return GeoTiffRaster(Path(spec[1]), reproject=spec[2])
    if kind == "mosaic":
        return MosaicRaster([Path(p) for p in spec[1]], spec[2])
    if kind == "photometric":  # vinemap.photometric.PhotometricSource.spec()
        from ..photometric import PhotometricSource

        return PhotometricSource(open_spec(spec[2]), np.frombuffer(spec[3], np.uint8).reshape(256, 3))
    raise ValueError(f"unknown raster spec {kind!r}")


def open_raster(path: str | os.PathLike, *, reproject: str | None = None) -> Tile | GeoTiffRaster:
    """A tile to read in row strips: GeoTIFFs and VRTs stay on disk, PNG/JPEG are decoded (:func:`read_tile`).

    ``reproject`` (a CRS) warps a GDAL-read raster to it on the fly.
    """
    path = Path(path)
    if _check_file(path):
        return GeoTiffRaster(path, reproject=reproject)
    if reproject is not None:
        raise ImageReadError(f"{path}: --reproject reads GeoTIFF or VRT rasters; convert the PNG/JPEG and its world "
                             f"file first (gdal_translate IN.png OUT.tif)")
    return read_tile(path)


# ------------------------------------------------------------------ mosaics
_RASTER_SUFFIXES = (".tif", ".tiff", ".vrt", ".png", ".jpg", ".jpeg")


def mosaic_inputs(paths) -> list[Path]:
    """The rasters of a build's inputs: files as given, a folder's rasters (sorted by name)."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.is_file() and q.suffix.lower() in _RASTER_SUFFIXES
                           and not q.name.startswith("."))
            if not found:
                raise ImageReadError(f"{p}: the folder holds no raster (GeoTIFF, VRT, PNG or JPEG)")
            out += found
        else:
            out.append(p)
    seen = set()
    for p in out:
        key = os.path.realpath(p)
        if key in seen:
            raise ImageReadError(f"{p}: given twice")
        seen.add(key)
    return out


def _georef_of(path: Path):
    """(width, height, transform, crs) of a raster without reading its pixels."""
    if _check_file(path):
        with GeoTiffRaster(path) as r:
            return r.width, r.height, r.transform, r.crs
    from PIL import Image

    try:
        with Image.open(path) as im:
            w, h = im.size
    except Exception:
        raise ImageReadError(f"{path}: not a readable image{_what_it_is(path)}") from None
    return w, h, read_world_file(path), read_prj_file(path)


class MosaicRaster:
    """Several north-up tiles of one CRS, pixel size and grid read as one raster, in row strips.

    Each tile is read as it would be alone (GeoTIFF/VRT through GDAL with its
    dataset mask; PNG/JPEG through Pillow with its alpha), so a mosaic gives
    the pixels, and the validity, of the raster the tiles were cut from.
    Gaps are no-data; where tiles overlap, a later tile's *valid* pixels win.
    Has the ``height``, ``width``, ``transform``, ``crs``, ``gsd``, ``path``
    and ``read_rows`` of :class:`GeoTiffRaster`.  Use as a context manager.
    """

    def __init__(self, paths: list[Path], name: str = "mosaic"):
        self.tiles, (self.width, self.height, self.transform, self.crs), self.offsets = _mosaic_layout(paths)
        self.path = Path(f"{name} (a mosaic of {len(paths)} tiles)")
        self._open: dict[int, object] = {}
        self._spec = ("mosaic", tuple(os.path.abspath(p) for p in paths), name)

    def spec(self):
        """What reopens this mosaic in another process (a dask worker): ``("mosaic", paths, name)``."""
        return self._spec

    @property
    def gsd(self) -> float | None:
        return _gsd(self.transform)

    #: tiles kept open at a time (least recently used closed first): a region's thousands of sheets
    #: neither exhaust the file handles nor stay decoded in memory
    MAX_OPEN = 16

    def _reader(self, i: int):
        if i in self._open:
            self._open[i] = self._open.pop(i)  # most recently used last
            return self._open[i]
        while len(self._open) >= self.MAX_OPEN:
            old = self._open.pop(next(iter(self._open)))
            if hasattr(old, "close"):
                old.close()
        p = self.tiles[i][0]
        self._open[i] = GeoTiffRaster(p) if _check_file(p) else read_tile(p)
        return self._open[i]

    def read_rows(self, r0: int, r1: int) -> tuple[np.ndarray, np.ndarray]:
        return self.read_window(r0, r1, 0, self.width)

    def read_window(self, r0: int, r1: int, c0: int, c1: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows ``r0 <= r < r1``, columns ``c0 <= c < c1`` of the mosaic: (RGB, valid); only the tiles
        the window meets are read, and only their part of it."""
        image = np.zeros((r1 - r0, c1 - c0, 3), np.uint8)
        valid = np.zeros((r1 - r0, c1 - c0), bool)
        for i, ((p, w, h, *_), (col, row)) in enumerate(zip(self.tiles, self.offsets)):
            a, b = max(r0, row), min(r1, row + h)
            c, d = max(c0, col), min(c1, col + w)
            if a >= b or c >= d:
                continue
            img, ok = self._reader(i).read_window(a - row, b - row, c - col, d - col)
            dst_img = image[a - r0:b - r0, c - c0:d - c0]
            dst_ok = valid[a - r0:b - r0, c - c0:d - c0]
            dst_img[ok] = img[ok]
            dst_ok |= ok
        return image, valid

    def close(self) -> None:
        for r in self._open.values():
            if hasattr(r, "close"):
                r.close()
        self._open.clear()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


#: the least share of its bounding box that a mosaic's tiles must cover (an L of three sheets covers 75 %,
#: two sheets corner to corner 50 %; two tiles kilometres apart well under 1 %)
MIN_MOSAIC_COVER = 0.25


def _mosaic_layout(paths: list[Path]):
    """(tile infos, (W, H, transform, crs), per-tile (col, row) offsets), with one-line errors for misfits."""
    infos = []
    for p in paths:
        w, h, t, crs = _georef_of(p)
        if t is None:
            raise ImageReadError(f"{p}: no georeference (GeoTIFF transform or world file), so it cannot be "
                                 f"placed in a mosaic")
        a, b, c, d, e, f = t
        if b != 0 or d != 0 or a <= 0 or e >= 0:
            raise ImageReadError(f"{p}: not a north-up raster; a mosaic needs north-up tiles")
        infos.append((p, w, h, a, e, c, f, crs))
    p0, _, _, a0, e0, _, _, crs0 = infos[0]
    for p, w, h, a, e, c, f, crs in infos[1:]:
        if crs != crs0:
            raise ImageReadError(f"{p}: CRS {crs} differs from {p0}'s {crs0}; reproject the tiles to one CRS "
                                 f"(e.g. gdalwarp -t_srs {crs0 or 'EPSG:25830'})")
        if not (math.isclose(a, a0, rel_tol=1e-9) and math.isclose(e, e0, rel_tol=1e-9)):
            raise ImageReadError(f"{p}: pixel size {a:g} x {-e:g} differs from {p0}'s {a0:g} x {-e0:g}; "
                                 f"resample the tiles to one pixel size")
    x0 = min(i[5] for i in infos)
    y0 = max(i[6] for i in infos)
    offsets = []
    for p, w, h, a, e, c, f, crs in infos:
        col, row = (c - x0) / a0, (f - y0) / e0
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            raise ImageReadError(f"{p}: its pixels are off {p0}'s pixel grid by a fraction of a pixel; "
                                 f"a mosaic needs tiles on one grid (resample with gdalwarp -tap)")
        offsets.append((int(round(col)), int(round(row))))
    W = max(o[0] + i[1] for o, i in zip(offsets, infos))
    H = max(o[1] + i[2] for o, i in zip(offsets, infos))
    covered = sum(i[1] * i[2] for i in infos)  # overlaps counted twice: an upper bound of the covered share
    if covered < MIN_MOSAIC_COVER * W * H:
        far = max(math.hypot(i[5] - j[5], i[6] - j[6]) for i in infos for j in infos)
        raise ImageReadError(
            f"mosaic of {len(paths)} tiles: they cover at most {100.0 * covered / (W * H):.0f} % of their "
            f"bounding box ({W}x{H} px; corners up to {far / 1000:.1f} km apart), so the map would be mostly "
            f"unknown: build the tiles (or the groups that touch) separately, or give a VRT of them if that "
            f"sparse map is meant")
    _check_size(Path(f"mosaic of {len(paths)} tiles"), W, H)
    return infos, (W, H, (a0, 0.0, x0, 0.0, e0, y0), crs0), offsets


def mosaic_vrt(paths: list[Path]) -> str:
    """A GDAL VRT (XML) of the tiles of :class:`MosaicRaster`, for a GIS: each tile at its offset, the
    alpha band from each tile's mask (GDAL's ``mask,1``), absolute tile paths.

    vinemap itself reads mosaics through :class:`MosaicRaster` (each tile with
    its own dataset mask); this VRT is what it writes beside the map.
    """
    from xml.sax.saxutils import escape

    infos, (W, H, t, crs0), offsets = _mosaic_layout(paths)
    x0, a0, y0, e0 = t[2], t[0], t[5], t[4]
    srs = ""
    if crs0:
        from rasterio.crs import CRS

        srs = f"  <SRS>{escape(CRS.from_user_input(crs0).to_wkt())}</SRS>\n"
    xml = [f'<VRTDataset rasterXSize="{W}" rasterYSize="{H}">\n', srs,
           f"  <GeoTransform>{x0!r}, {a0!r}, 0.0, {y0!r}, 0.0, {e0!r}</GeoTransform>\n"]
    bands = [(1, "Red"), (2, "Green"), (3, "Blue"), (4, "Alpha")]
    for band, interp in bands:
        xml.append(f'  <VRTRasterBand dataType="Byte" band="{band}">\n'
                   f"    <ColorInterp>{interp}</ColorInterp>\n")
        for (p, w, h, *_), (col, row) in zip(infos, offsets):
            src = escape(os.path.abspath(p))
            if band < 4:  # a later tile's pixels win only where its mask is valid (UseMaskBand, GDAL >= 3.3)
                xml.append(f'    <ComplexSource><SourceFilename relativeToVRT="0">{src}</SourceFilename>'
                           f"<SourceBand>{band}</SourceBand>"
                           f'<SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/>'
                           f'<DstRect xOff="{col}" yOff="{row}" xSize="{w}" ySize="{h}"/>'
                           f"<UseMaskBand>true</UseMaskBand></ComplexSource>\n")
            else:  # alpha: 255 inside every tile's valid pixels (its mask), 0 in the gaps between tiles
                xml.append(f'    <ComplexSource><SourceFilename relativeToVRT="0">{src}</SourceFilename>'
                           f"<SourceBand>mask,1</SourceBand>"
                           f'<SrcRect xOff="0" yOff="0" xSize="{w}" ySize="{h}"/>'
                           f'<DstRect xOff="{col}" yOff="{row}" xSize="{w}" ySize="{h}"/></ComplexSource>\n')
        xml.append("  </VRTRasterBand>\n")
    xml.append("</VRTDataset>\n")
    return "".join(xml)


def read_mask(path: str | os.PathLike, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Read an 8-bit label mask (0 other, 1 vineyard, 2 trees, 3 road, 4 structure, 255 void).

    Raises
    ------
    MaskError
        Wrong size for its tile or labels outside {0, 1, 2, 3, 4, 255}.
    """
    from PIL import Image, UnidentifiedImageError

    path = Path(path)
    if not path.is_file():
        raise ImageReadError(f"{path}: no such file")
    limit = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # the declared size is checked below, before decoding
    try:
        with Image.open(path) as im:
            _check_size(path, *im.size)
            if im.mode not in ("L", "P"):
                raise MaskError(f"{path}: mask must be an 8-bit single-channel image, got mode {im.mode}")
            arr = np.array(im)  # palette masks: the indices are the labels
    except (MaskError, ImageReadError):
        raise
    except (UnidentifiedImageError, OSError, SyntaxError, ValueError) as exc:
        raise ImageReadError(f"{path}: not a readable mask image ({type(exc).__name__})") from None
    finally:
        Image.MAX_IMAGE_PIXELS = limit
    arr = np.asarray(arr, np.uint8)
    if shape is not None and arr.shape != tuple(shape):
        raise MaskError(f"{path}: mask is {arr.shape[1]}x{arr.shape[0]} px but its tile is "
                        f"{shape[1]}x{shape[0]} px")
    bad = np.setdiff1d(np.unique(arr), MASK_LABELS)
    if bad.size:
        raise MaskError(f"{path}: mask holds labels {bad.tolist()[:5]} outside {{0, 1, 2, 3, 4, 255}}")
    return arr


def encode_png(image: np.ndarray, *, palette: np.ndarray | None = None, compression: int = 1) -> bytes:
    """Deterministic PNG bytes of an (M, N, 3) uint8 RGB array, an (M, N) uint8 grey one, or an (M, N) uint8
    index with its ``palette`` ((K, 3) uint8, K <= 256: an 8-bit palette PNG).

    ``compression`` is zlib's level (0-9).  Every row is written with PNG's
    "up" filter instead of libpng's per-row trial of all five (2x faster for
    the same size), and one-channel pictures with zlib's run-length strategy:
    these pictures are for people and the maps are PGM, so the defaults
    favour speed.
    """
    import cv2

    image = np.ascontiguousarray(image)
    if palette is not None:
        palette = np.asarray(palette, np.uint8)
        if image.ndim != 2 or palette.ndim != 2 or palette.shape[1] != 3 or not 0 < len(palette) <= 256:
            raise ValueError("a palette picture is an (M, N) uint8 index with a (K <= 256, 3) palette")
    if image.ndim == 3:
        image = np.ascontiguousarray(image[..., ::-1])  # RGB -> BGR for OpenCV
    params = [cv2.IMWRITE_PNG_COMPRESSION, int(compression), cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_UP]
    if image.ndim == 2:
        params += [cv2.IMWRITE_PNG_STRATEGY, cv2.IMWRITE_PNG_STRATEGY_RLE]
    ok, buf = cv2.imencode(".png", image, params)
    if not ok:
        raise ImageReadError("could not encode PNG")
    data = buf.tobytes()
    return data if palette is None else _as_palette_png(data, palette)


def _png_chunk(kind: bytes, payload: bytes) -> bytes:
    import zlib

    return len(payload).to_bytes(4, "big") + kind + payload + zlib.crc32(kind + payload).to_bytes(4, "big")


def _as_palette_png(data: bytes, palette: np.ndarray) -> bytes:
    """An 8-bit greyscale PNG made a palette PNG: the pixel bytes of both are the same (one byte a pixel), so
    only the header's colour type changes and a PLTE chunk goes before the first IDAT."""
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR" or data[24:26] != b"\x08\x00":
        raise ImageReadError("could not encode PNG: not an 8-bit greyscale PNG to give a palette")
    ihdr = bytearray(data[16:29])
    ihdr[9] = 3  # colour type 3: palette
    out = [data[:8], _png_chunk(b"IHDR", bytes(ihdr))]
    pos = 33
    while pos < len(data):
        n = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        if kind == b"IDAT":
            out.append(_png_chunk(b"PLTE", palette.tobytes()))
            out.append(data[pos:])
            break
        out.append(data[pos:pos + 12 + n])
        pos += 12 + n
    else:
        raise ImageReadError("could not encode PNG: no image data")
    return b"".join(out)
