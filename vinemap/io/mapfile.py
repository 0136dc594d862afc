"""ROS ``map_server`` map files: a YAML description plus an image (PGM).

:func:`write_map` writes what ROS 1 ``map_saver`` writes (a binary P5 PGM with
free 254, occupied 0, unknown 205 and a trinary YAML), so the map loads the
same in ROS 1 ``map_server``, nav2 humble and nav2 jazzy and later.
:func:`read_map` reads any ``map_server`` map with the loaders' semantics.

Grids are in *image order* (row 0 = top row of the image = largest y).  The
only vertical flip is :meth:`OccupancyMap.occupancy_grid_data`, which returns
the ``nav_msgs/OccupancyGrid`` order (``data[0]`` = bottom-left cell).

References
----------
ROS 1 ``map_server`` (navigation, noetic-devel) ``src/main.cpp``,
``src/image_loader.cpp`` and ``src/map_saver.cpp``; nav2 ``nav2_map_server``
``src/map_io.cpp`` (humble and main).  Summary: ``shared/reference/ros-map-format.md``.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from ..errors import MapFormatError
from ..errors import finite as _finite  # False for a 400-digit YAML number
from ..grid import cell_to_xy, check_grid, xy_to_cell
from .atomic import write_map_set

__all__ = [
    "MAP_MODES",
    "MAX_CELLS",
    "MapMetadata",
    "OccupancyMap",
    "encode_pgm",
    "map_yaml_text",
    "write_map",
    "read_map",
    "map_files",
]

#: The ``mode`` values the loaders accept (case-sensitive, as in ROS 1).
MAP_MODES = ("trinary", "scale", "raw")

#: Largest width or height nav2 (jazzy and later) accepts for an OccupancyGrid.
MAX_CELLS = 32767

#: PGM pixel values ``map_saver`` writes.
PGM_FREE, PGM_OCCUPIED, PGM_UNKNOWN = 254, 0, 205

_REQUIRED_KEYS = ("image", "resolution", "origin", "negate", "occupied_thresh", "free_thresh")
_STANDARD_KEYS = _REQUIRED_KEYS + ("mode",)


# --------------------------------------------------------------------------- metadata




def _short(value) -> str:
    """repr of a value for a message, cut to 40 characters."""
    text = repr(value)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def _plain(value):
    """*value* as plain YAML types: numpy scalars/arrays and tuples become Python ones."""
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


@dataclass(frozen=True)
class MapMetadata:
    """The keys of a ``map_server`` map YAML file; validates itself when built.

    Parameters
    ----------
    image : str
        Path of the image, relative to the YAML file's folder (write a bare
        file name).
    resolution : float
        Cell size in metres per cell, > 0.
    origin : (3,) tuple of float
        ``[x, y, yaw]`` of the lower-left corner of the lower-left cell in the
        map frame, metres and radians.  Costmaps and AMCL ignore yaw.
    negate : {0, 1}, optional
        1 swaps the meaning of black and white.  Only the integers 0 and 1
        are accepted (ROS 1 refuses ``true``/``false``).
    occupied_thresh : float, optional
        Occupancy probability above which a pixel is occupied, in [0, 1].
    free_thresh : float, optional
        Occupancy probability below which a pixel is free, in [0, 1] and
        < `occupied_thresh`.
    mode : {'trinary', 'scale', 'raw'}, optional
        How pixels become occupancy values (case-sensitive).
    extras : dict, optional
        Further YAML keys (for example ``crs`` and ``transform`` for
        georeferencing).  The loaders ignore them; they are written after the
        standard keys and read back unchanged.  Tuples and numpy values are
        stored as plain lists and numbers.

    Raises
    ------
    MapFormatError
        A value is invalid; the message starts with the key, e.g.
        ``"origin: should have 3 elements, not 2"``.

    Examples
    --------
    >>> MapMetadata("tile.pgm", 0.05, (419595.5, 4623566.5, 0.0)).free_thresh
    0.196
    >>> MapMetadata("tile.pgm", -1, (0, 0, 0))
    Traceback (most recent call last):
    ...
    vinemap.errors.MapFormatError: resolution: must be > 0, got -1
    """

    image: str
    resolution: float
    origin: tuple[float, float, float]
    negate: int = 0
    occupied_thresh: float = 0.65
    free_thresh: float = 0.196
    mode: str = "trinary"
    extras: dict = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        if not isinstance(self.image, str) or not self.image:
            raise MapFormatError(f"image: should be a non-empty file name, got {self.image!r}")
        if "\x00" in self.image:
            raise MapFormatError(f"image: contains a NUL character, which no file name can hold: {self.image!r}")

        if not _is_real(self.resolution):
            raise MapFormatError(f"resolution: should be a number (m/cell), got {self.resolution!r}")
        if not _finite(self.resolution):
            raise MapFormatError(f"resolution: must be a finite number, got {_short(self.resolution)}")
        if not self.resolution > 0:
            raise MapFormatError(f"resolution: must be > 0, got {self.resolution}")
        set_(self, "resolution", float(self.resolution))

        origin = self.origin
        if isinstance(origin, np.ndarray):
            origin = origin.tolist()
        if isinstance(origin, (str, bytes)) or not isinstance(origin, (list, tuple)):
            raise MapFormatError(f"origin: should be a list [x, y, yaw], got {origin!r}")
        if len(origin) != 3:
            raise MapFormatError(f"origin: should have 3 elements, not {len(origin)}")
        for name, v in zip(("x", "y", "yaw"), origin):
            if not _is_real(v) or not _finite(v):
                raise MapFormatError(f"origin: {name} should be a finite number, got {_short(v)}")
        set_(self, "origin", tuple(float(v) + 0.0 for v in origin))  # + 0.0: no -0.0

        negate = self.negate
        if isinstance(negate, np.integer):
            negate = int(negate)
        if type(negate) is not int or negate not in (0, 1):
            raise MapFormatError(
                f"negate: must be the integer 0 or 1 (ROS 1 accepts only an int), got {negate!r}"
            )
        set_(self, "negate", negate)

        for key in ("occupied_thresh", "free_thresh"):
            v = getattr(self, key)
            if not _is_real(v):
                raise MapFormatError(f"{key}: should be a number in [0, 1], got {v!r}")
            if not 0.0 <= v <= 1.0:
                raise MapFormatError(f"{key}: must be in [0, 1], got {v}")
            set_(self, key, float(v))
        if not self.free_thresh < self.occupied_thresh:
            raise MapFormatError(
                f"free_thresh: must be < occupied_thresh ({self.occupied_thresh}), got {self.free_thresh}"
            )

        if self.mode not in MAP_MODES:
            raise MapFormatError(
                f"mode: must be one of {', '.join(MAP_MODES)} (case-sensitive), got {self.mode!r}"
            )

        if not isinstance(self.extras, dict):
            raise MapFormatError(f"extras: should be a dict of further YAML keys, got {self.extras!r}")
        for key in self.extras:
            if not isinstance(key, str):
                raise MapFormatError(f"extras: keys must be strings, got {key!r}")
            if key in _STANDARD_KEYS:
                raise MapFormatError(f"extras: {key!r} is a standard map key; set the field instead")
        set_(self, "extras", _plain(dict(self.extras)))

    @classmethod
    def from_dict(cls, doc: dict[str, Any]) -> "MapMetadata":
        """Build from a parsed map YAML mapping, as the loaders read it.

        Numbers may also be strings a C++ stream parses as numbers (yaml-cpp
        reads ``resolution: 1e-2`` as 0.01 while PyYAML leaves it a string).
        Keys other than the standard ones go to `extras`.

        Raises
        ------
        MapFormatError
            A required key is missing (``"missing required key 'resolution'"``)
            or a value is invalid (the message starts with the key).
        """
        if not isinstance(doc, dict):
            raise MapFormatError(
                f"should be a YAML mapping of map keys (image, resolution, ...), got {type(doc).__name__}"
            )
        for key in _REQUIRED_KEYS:
            if key not in doc:
                raise MapFormatError(f"missing required key {key!r}")
        origin = doc["origin"]
        if isinstance(origin, list):
            origin = [_yaml_number("origin", v) for v in origin]
        return cls(
            image=doc["image"],
            resolution=_yaml_number("resolution", doc["resolution"]),
            origin=origin,
            negate=_yaml_int("negate", doc["negate"]),
            occupied_thresh=_yaml_number("occupied_thresh", doc["occupied_thresh"]),
            free_thresh=_yaml_number("free_thresh", doc["free_thresh"]),
            mode=doc.get("mode", "trinary"),
            extras={k: v for k, v in doc.items() if k not in _STANDARD_KEYS},
        )

    def to_dict(self) -> dict[str, Any]:
        """The YAML mapping: the standard keys in ``map_saver`` order, then `extras`."""
        return {
            "image": self.image,
            "mode": self.mode,
            "resolution": self.resolution,
            "origin": list(self.origin),
            "negate": self.negate,
            "occupied_thresh": self.occupied_thresh,
            "free_thresh": self.free_thresh,
            **self.extras,
        }


def _yaml_number(key: str, value):
    """A YAML scalar as yaml-cpp's ``as<double>()`` would read it; else unchanged."""
    if isinstance(value, str):
        try:
            return float(value.strip())
        except ValueError:
            raise MapFormatError(f"{key}: should be a number, got {value!r}") from None
    return value


def _yaml_int(key: str, value):
    """A YAML scalar as yaml-cpp's ``as<int>()`` would read it; else unchanged."""
    if isinstance(value, str):
        try:
            return int(value.strip(), 10)
        except ValueError:
            raise MapFormatError(f"{key}: should be an integer, got {value!r}") from None
    return value


# --------------------------------------------------------------------------- the map


@dataclass(frozen=True, eq=False)
class OccupancyMap:
    """An occupancy grid with its map metadata.

    Parameters
    ----------
    grid : (H, W) array of int8
        Cell values in image order (row 0 = top row of the image = largest y):
        -1 unknown, 0 free, 100 occupied (``scale`` and ``raw`` maps may hold
        other values in 0..100).
    metadata : MapMetadata
    yaml_path : Path, optional
        The YAML file the map was read from.

    Notes
    -----
    Cell ``(row, col)`` spans ``x in [ox + col*res, ox + (col+1)*res)`` and
    ``y in [oy + (H-row-1)*res, oy + (H-row)*res)``, where ``(ox, oy)`` is the
    origin.  The origin's yaw is ignored, as costmaps and AMCL ignore it.

    Examples
    --------
    >>> import numpy as np
    >>> m = OccupancyMap(np.array([[100, 0], [0, 0]], np.int8),
    ...                  MapMetadata("m.pgm", 0.5, (10.0, 20.0, 0.0)))
    >>> m.xy(0, 0)
    (10.25, 20.75)
    >>> m.rowcol(10.25, 20.75)
    (0, 0)
    >>> m.occupancy_grid_data()
    array([  0,   0, 100,   0], dtype=int8)
    """

    grid: np.ndarray
    metadata: MapMetadata
    yaml_path: Path | None = None

    def __post_init__(self) -> None:
        grid = np.asarray(self.grid)
        if grid.ndim != 2:
            raise MapFormatError(f"grid: should be a 2-D (H, W) array, got shape {grid.shape}")
        if grid.dtype != np.int8:
            raise MapFormatError(f"grid: should have dtype int8, got {grid.dtype}")
        if not isinstance(self.metadata, MapMetadata):
            raise MapFormatError(f"metadata: should be a MapMetadata, got {type(self.metadata).__name__}")
        object.__setattr__(self, "grid", grid)
        if self.yaml_path is not None:
            object.__setattr__(self, "yaml_path", Path(self.yaml_path))

    @property
    def height(self) -> int:
        """Number of rows (cells along y)."""
        return int(self.grid.shape[0])

    @property
    def width(self) -> int:
        """Number of columns (cells along x)."""
        return int(self.grid.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        """``(height, width)`` in cells."""
        return (self.height, self.width)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of the map in metres (map frame)."""
        ox, oy, _ = self.metadata.origin
        res = self.metadata.resolution
        return (ox, oy, ox + self.width * res, oy + self.height * res)

    def xy(self, row, col):
        """Map-frame coordinates of cell centres.

        Parameters
        ----------
        row, col : int or array of int
            Cell indices in image order (row 0 = top).

        Returns
        -------
        x, y : float or array of float
            ``x = ox + (col + 0.5) * res``, ``y = oy + (H - row - 0.5) * res``.
        """
        x, y = cell_to_xy(row, col, resolution=self.metadata.resolution, origin=self.metadata.origin,
                          shape=self.shape)
        if x.ndim == 0 and y.ndim == 0:
            return float(x), float(y)
        return x, y

    def rowcol(self, x, y):
        """Cell indices of map-frame points: the inverse of :meth:`xy`.

        Parameters
        ----------
        x, y : float or array of float
            Finite map-frame coordinates in metres.

        Returns
        -------
        row, col : int or array of int
            ``col = floor((x - ox) / res)``, ``row = H - 1 - floor((y - oy) / res)``.
            Points off the map give indices outside the grid; check them with
            :meth:`contains`.

        Raises
        ------
        MapFormatError
            A coordinate is not finite.
        """
        x = np.asarray(x, dtype=np.float64)
        y = np.asarray(y, dtype=np.float64)
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            raise MapFormatError("x, y: coordinates must be finite numbers")
        row, col = xy_to_cell(x, y, resolution=self.metadata.resolution, origin=self.metadata.origin,
                              shape=self.shape)
        if row.ndim == 0 and col.ndim == 0:
            return int(row), int(col)
        return row, col

    def contains(self, row, col):
        """Whether cell indices lie inside the grid (bool or array of bool)."""
        row = np.asarray(row)
        col = np.asarray(col)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        return bool(inside) if inside.ndim == 0 else inside

    def occupancy_grid_data(self) -> np.ndarray:
        """The cells as a flat int8 array in ``nav_msgs/OccupancyGrid`` order.

        ``data[0]`` is the bottom-left cell, rows run along x and then upwards
        (``data[i + W * j]`` is column ``i`` of the ``j``-th row from the bottom).
        """
        return np.ascontiguousarray(self.grid[::-1]).ravel()


# --------------------------------------------------------------------------- writing


def _format_float(value: float) -> str:
    """Shortest digits that read back exactly, never in exponent notation."""
    return np.format_float_positional(float(value) + 0.0, unique=True, trim="0")


def encode_pgm(grid, *, creator: str = "vinemap") -> bytes:
    """Encode a trinary grid as a binary PGM exactly as ``map_saver`` does.

    Parameters
    ----------
    grid : (H, W) array of int
        Values in {-1, 0, 100}, image order (row 0 is the first image row).
    creator : str, optional
        Text of the ``# CREATOR:`` comment line (one line of printable ASCII).

    Returns
    -------
    data : bytes
        ``P5``, the comment, ``W H``, maxval 255, then one byte per cell:
        free 254, occupied 0, unknown 205.

    Raises
    ------
    MapFormatError
        `grid` is not 2-D, is empty or holds other values; `creator` is not
        one line of printable ASCII.

    Examples
    --------
    >>> encode_pgm([[0, 100, -1]])
    b'P5\\n# CREATOR: vinemap\\n3 1\\n255\\n\\xfe\\x00\\xcd'
    """
    return _encode_pgm(check_grid(grid, error=MapFormatError), creator)


def _encode_pgm(grid: np.ndarray, creator: str) -> bytes:
    """encode_pgm for an already checked int8 grid."""
    if not isinstance(creator, str) or not (creator.isascii() and creator.isprintable()):
        raise MapFormatError(f"creator: should be one line of printable ASCII, got {creator!r}")
    lut = np.zeros(256, dtype=np.uint8)  # indexed by the cell value's byte
    lut[np.uint8(0)] = PGM_FREE
    lut[np.uint8(100)] = PGM_OCCUPIED
    lut[np.int8(-1).view(np.uint8)] = PGM_UNKNOWN
    pixels = lut[grid.view(np.uint8)]
    height, width = grid.shape
    header = f"P5\n# CREATOR: {creator}\n{width} {height}\n255\n".encode("ascii")
    return b"".join((header, np.ascontiguousarray(pixels).data))  # one copy of the pixels, not two


def _yaml_scalar(key: str, value: str) -> str:
    """``key: value`` with the string quoted only where YAML needs it."""
    return yaml.safe_dump({key: value}, default_flow_style=False, width=1 << 30, allow_unicode=True)


def map_yaml_text(metadata: MapMetadata) -> str:
    """The map YAML text for *metadata*, in ``map_saver``'s key order.

    Numbers are written with the shortest digits that read back exactly and
    never in exponent notation (UTM origins keep every digit); `negate` is an
    integer; `extras` follow the standard keys.

    Examples
    --------
    >>> print(map_yaml_text(MapMetadata("tile.pgm", 0.05, (419595.5, 4623566.5, 0))), end="")
    image: tile.pgm
    mode: trinary
    resolution: 0.05
    origin: [419595.5, 4623566.5, 0.0]
    negate: 0
    occupied_thresh: 0.65
    free_thresh: 0.196
    """
    m = metadata
    lines = [
        _yaml_scalar("image", m.image),
        _yaml_scalar("mode", m.mode),
        f"resolution: {_format_float(m.resolution)}\n",
        "origin: [" + ", ".join(_format_float(v) for v in m.origin) + "]\n",
        f"negate: {m.negate:d}\n",
        f"occupied_thresh: {_format_float(m.occupied_thresh)}\n",
        f"free_thresh: {_format_float(m.free_thresh)}\n",
    ]
    for key, value in m.extras.items():
        # One key at a time keeps the top level in block style; lists of
        # numbers (a transform) are written on one line.
        try:
            if isinstance(value, dict) and value:  # a mapping in block style, one level down the same rule
                lines.append(yaml.safe_dump({key: None}, sort_keys=False).replace("null", "").rstrip() + "\n")
                for k, v in value.items():
                    flow = None if isinstance(v, list) and v else False
                    text = yaml.safe_dump({k: v}, default_flow_style=flow, sort_keys=False, width=1 << 30,
                                          allow_unicode=True)
                    lines.append("".join("  " + line for line in text.splitlines(keepends=True)))
                continue
            flow = None if isinstance(value, list) and value else False
            lines.append(yaml.safe_dump({key: value}, default_flow_style=flow, sort_keys=False,
                                        width=1 << 30, allow_unicode=True))
        except yaml.YAMLError as exc:
            raise MapFormatError(f"extras: {key!r} cannot be written as YAML ({exc})") from None
    return "".join(lines)


def _decodes_canonically(metadata: MapMetadata) -> bool:
    """Whether 0/254/205 decode to occupied/free/unknown under strict and inclusive rules."""
    occ, free = metadata.occupied_thresh, metadata.free_thresh
    p_occ, p_free, p_unknown = (255 - PGM_OCCUPIED) / 255, (255 - PGM_FREE) / 255, (255 - PGM_UNKNOWN) / 255
    return p_occ > occ and p_free < free and free < p_unknown < occ


def _stem_paths(stem) -> tuple[Path, Path]:
    stem = Path(stem)
    if stem.suffix.lower() in (".yaml", ".yml", ".pgm"):
        stem = stem.with_suffix("")
    if not stem.name or stem.name in (".", ".."):
        raise MapFormatError(f"stem: should name the map files (e.g. maps/tile), got {str(stem)!r}")
    return stem.parent / f"{stem.name}.yaml", stem.parent / f"{stem.name}.pgm"


def write_map(
    grid,
    metadata: MapMetadata,
    stem: str | os.PathLike,
    *,
    overwrite: bool = False,
    creator: str = "vinemap",
) -> tuple[Path, Path]:
    """Write ``stem.yaml`` and the PGM it names, ``stem.TAG.pgm``, in ``map_saver`` format.

    Parameters
    ----------
    grid : (H, W) array of int
        Values in {-1, 0, 100}, image order (row 0 = top = largest y).
    metadata : MapMetadata
        Resolution, origin and extras.  Its `image` is replaced by the bare
        file name of the PGM.  It must describe a trinary, ``negate: 0``,
        north-up (yaw 0) map whose thresholds decode 0/254/205 the same in
        every loader (the defaults 0.65 / 0.196 do).
    stem : path-like
        Output path without extension (``maps/tile`` writes ``maps/tile.yaml``
        and ``maps/tile.TAG.pgm``, TAG the first 8 hex digits of the PGM's
        SHA-256); a ``.yaml`` or ``.pgm`` suffix is dropped.
    overwrite : bool, optional
        Replace existing files.
    creator : str, optional
        Text of the PGM ``# CREATOR:`` comment.

    Returns
    -------
    yaml_path, pgm_path : Path

    Raises
    ------
    MapFormatError
        The grid is wider or taller than 32767 cells (nav2 refuses it: write
        it at a coarser resolution), the resolution is under 1e-6 m, or the
        grid or metadata cannot be written as a portable trinary map.
    OutputExistsError
        An output file exists and `overwrite` is False; nothing is written.

    Notes
    -----
    The PGM is written first under its tagged name, then the YAML is renamed
    over the old one (the commit point, see
    :func:`vinemap.io.atomic.write_map_set`), so whatever stops the run the
    YAML names a whole PGM of its own generation; the superseded PGM (and an
    untagged ``stem.pgm`` of earlier versions) is removed after it.
    Identical input gives byte-identical files under the same names.
    """
    grid = check_grid(grid, error=MapFormatError)
    if not isinstance(metadata, MapMetadata):
        raise MapFormatError(f"metadata: should be a MapMetadata, got {type(metadata).__name__}")
    height, width = grid.shape
    if width > MAX_CELLS or height > MAX_CELLS:
        raise MapFormatError(
            f"grid: {width} x {height} cells (width x height) is larger than the {MAX_CELLS} cells "
            f"per side that nav2 loads; write it at a coarser resolution (--map-resolution) "
            "or split the raster"
        )
    if metadata.resolution < 1e-6:
        raise MapFormatError(f"resolution: nav2 refuses maps finer than 1e-6 m/cell, got {metadata.resolution}")
    if metadata.mode != "trinary":
        raise MapFormatError(f"mode: write_map writes trinary maps, got {metadata.mode!r}")
    if metadata.negate != 0:
        raise MapFormatError(f"negate: write_map writes negate: 0 maps (as map_saver does), got {metadata.negate}")
    if metadata.origin[2] != 0.0:
        raise MapFormatError(
            f"origin: yaw must be 0 (costmaps and AMCL ignore yaw; keep the raster north-up), "
            f"got {metadata.origin[2]}"
        )
    if not _decodes_canonically(metadata):
        raise MapFormatError(
            f"occupied_thresh/free_thresh: {metadata.occupied_thresh}/{metadata.free_thresh} would not read "
            "back the written pixels 0/254/205 as occupied/free/unknown in every loader; use 0.65/0.196"
        )
    yaml_path, _ = _stem_paths(stem)
    pgm = _encode_pgm(grid, creator)

    def make_yaml(names):
        return map_yaml_text(dataclasses.replace(metadata, image=names[".pgm"])).encode("utf-8")

    paths = write_map_set(yaml_path.parent, yaml_path.stem, [(".pgm", pgm)], make_yaml, overwrite=overwrite,
                          legacy=(".pgm",))
    return yaml_path, paths[0]


# --------------------------------------------------------------------------- reading


def _pnm_header(data: bytes) -> tuple[str, int] | None:
    """``(magic, maxval)`` of a PNM file, or None when *data* is not PNM."""
    if len(data) < 2 or data[:1] != b"P" or data[1:2] not in b"123456":
        return None
    magic = data[:2].decode()
    tokens: list[bytes] = []
    i, n = 2, len(data)
    need = 3 if magic in ("P2", "P3", "P5", "P6") else 2
    while len(tokens) < need and i < n:
        c = data[i : i + 1]
        if c == b"#":
            while i < n and data[i : i + 1] not in (b"\n", b"\r"):
                i += 1
        elif c.isspace():
            i += 1
        else:
            j = i
            while j < n and not data[j : j + 1].isspace() and data[j : j + 1] != b"#":
                j += 1
            tokens.append(data[i:j])
            i = j
    if len(tokens) < need:
        raise ValueError("truncated PNM header")
    maxval = int(tokens[2]) if need == 3 else 1
    return magic, maxval


def _check_declared_size(where: str, image_path: Path, data: bytes) -> tuple[int, int] | None:
    """Refuse an image whose header declares more pixels than the tile reader's limit, before decoding it
    (a 279 KB PNG can declare 16000 x 16000).  *data* may be the file's head only.  Returns the declared
    (width, height), or None when Pillow cannot read the header."""
    import io

    from PIL import Image

    from .image import max_pixels

    bomb = Image.MAX_IMAGE_PIXELS
    Image.MAX_IMAGE_PIXELS = None  # only the header is read here; the limit is vinemap's own
    try:
        with Image.open(io.BytesIO(data)) as im:
            w, h = im.size
    except Exception:  # not something Pillow knows: the decoder says so next
        return None
    finally:
        Image.MAX_IMAGE_PIXELS = bomb
    limit = max_pixels()
    if w * h > limit:
        raise MapFormatError(f"{where}: image: {image_path} declares {w}x{h} pixels, over the limit of {limit} "
                             f"(VINEMAP_MAX_PIXELS)")
    return w, h


#: the head of a map image read first: its header is checked before the rest is read
_IMAGE_HEAD_BYTES = 1 << 20
#: bytes an image file may hold per declared pixel, by PNM magic (ASCII: "255 " per sample); others (PNG, at
#: worst a little over its raw RGBA; BMP; JPEG) 5; and slack for headers, comments and metadata chunks
_BYTES_PER_PIXEL = {"P1": 2, "P2": 4, "P3": 12, "P4": 1, "P5": 1, "P6": 3}
_OTHER_BYTES_PER_PIXEL, _IMAGE_SLACK_BYTES = 5, 16 << 20


class _ImageMissing(MapFormatError):
    """The image a map YAML names is not there (perhaps replaced by a writer since the YAML was read)."""


def _read_image_bytes(where: str, image_path: Path) -> bytes:
    """The map image's bytes, after its header and its size on disk are checked against the pixel limit: a
    sparse file (4 KB on disk, 6 GB long) or a header declaring a huge size is refused before it is read."""
    from .image import max_pixels

    try:
        with open(image_path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            head = fh.read(_IMAGE_HEAD_BYTES)
            try:
                pnm = _pnm_header(head)
            except ValueError:
                pnm = None  # a truncated header: reported once the whole file is read
            declared = _check_declared_size(where, image_path, head)
            pixels = declared[0] * declared[1] if declared else max_pixels()
            per_pixel = _BYTES_PER_PIXEL.get(pnm[0], 12) if pnm else _OTHER_BYTES_PER_PIXEL
            if pnm and pnm[1] > 255:  # 16-bit samples (refused next, in their own words)
                per_pixel *= 2
            budget = per_pixel * pixels + _IMAGE_SLACK_BYTES
            if size > budget:
                what = (f"more than its declared {declared[0]}x{declared[1]} pixels need" if declared
                        else f"more than an image of the limit of {max_pixels()} pixels (VINEMAP_MAX_PIXELS) needs")
                raise MapFormatError(f"{where}: image: {image_path} is {size} bytes long, {what}; "
                                     f"not a map image (a sparse or padded file?)")
            if len(head) < _IMAGE_HEAD_BYTES:
                return head
            rest = fh.read(budget + 1 - len(head))  # bounded even if the file grows meanwhile
    except FileNotFoundError:  # gone since it was found (a writer replacing the map)
        raise _ImageMissing(f"{where}: image: file not found: {image_path}") from None
    except OSError as exc:
        raise MapFormatError(f"{where}: image: cannot read {image_path} ({exc.strerror or exc})") from None
    data = head + rest
    if len(data) > budget:
        raise MapFormatError(f"{where}: image: {image_path} grew while it was read; not a map image")
    return data


def _decode_image(data: bytes) -> np.ndarray | None:
    """cv2.imdecode with OpenCV's own error logging silenced."""
    logging_ = getattr(getattr(cv2, "utils", None), "logging", None)
    previous = None
    if logging_ is not None:
        previous = logging_.getLogLevel()
        logging_.setLogLevel(logging_.LOG_LEVEL_SILENT)
    try:
        return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        return None
    finally:
        if logging_ is not None:
            logging_.setLogLevel(previous)


def _load_pixels(where: str, image_path: Path) -> np.ndarray:
    """The image as an (H, W) or (H, W, C) uint8 array, as the loaders see it."""
    if not image_path.exists():
        raise _ImageMissing(f"{where}: image: file not found: {image_path}")
    if not image_path.is_file():
        raise MapFormatError(f"{where}: image: not a file: {image_path}")
    data = _read_image_bytes(where, image_path)
    try:
        pnm = _pnm_header(data)
    except ValueError:
        raise MapFormatError(f"{where}: image: {image_path} is not a readable image (bad PNM header)") from None
    if pnm is not None:
        magic, maxval = pnm
        if magic in ("P1", "P4"):
            raise MapFormatError(
                f"{where}: image: {image_path} is a 1-bit PBM, which the loaders read differently; "
                "save it as an 8-bit grayscale PGM"
            )
        if not 1 <= maxval <= 255:
            raise MapFormatError(
                f"{where}: image: {image_path} has maxval {maxval}; only 8-bit images "
                "(maxval <= 255) are supported"
            )
    elif data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 25 and data[25] == 3:
        raise MapFormatError(
            f"{where}: image: {image_path} is a palette PNG, which ROS 1 reads as palette indices "
            "and nav2 as colours; save it as 8-bit grayscale"
        )
    _check_declared_size(where, image_path, data)
    pixels = _decode_image(data)
    if pixels is None:
        raise MapFormatError(f"{where}: image: {image_path} is not a readable image")
    if pixels.dtype != np.uint8:
        raise MapFormatError(
            f"{where}: image: {image_path} has {pixels.dtype} pixels; only 8-bit images are "
            "supported (convert it to 8-bit grayscale)"
        )
    if pixels.ndim == 3 and pixels.shape[2] == 1:
        pixels = pixels[:, :, 0]
    if pixels.ndim not in (2, 3) or (pixels.ndim == 3 and pixels.shape[2] not in (3, 4)):
        raise MapFormatError(f"{where}: image: {image_path} has unsupported shape {pixels.shape}")
    if pnm is not None and pnm[1] < 255:
        # SDL_image (ROS 1) stretches a smaller maxval to 0..255 with integer arithmetic.
        pixels = (pixels.astype(np.uint16) * 255 // pnm[1]).astype(np.uint8)
    return pixels


def _value_table(n_channels: int, meta: MapMetadata) -> tuple[np.ndarray, np.ndarray]:
    """Occupancy value for every possible channel sum, as ROS 1 ``image_loader.cpp`` computes it.

    Also returns which sums fall between the thresholds (where ``scale`` mode
    looks at alpha).
    """
    mean = np.arange(255 * n_channels + 1, dtype=np.float64) / n_channels
    if meta.negate:
        mean = 255 - mean
    if meta.mode == "raw":
        value = np.trunc(mean)
        table = np.where((value >= 0) & (value <= 100), value, -1).astype(np.int8)
        return table, np.zeros(table.shape, dtype=bool)
    p = (255 - mean) / 255.0
    occ, free = meta.occupied_thresh, meta.free_thresh
    between = (p >= free) & (p <= occ)
    table = np.full(p.shape, -1, dtype=np.int8)
    if meta.mode == "scale":
        table[between] = np.trunc(99 * ((p[between] - free) / (occ - free))).astype(np.int8)
    table[p < free] = 0
    table[p > occ] = 100
    return table, between


def _pixels_to_grid(pixels: np.ndarray, meta: MapMetadata) -> np.ndarray:
    """Occupancy values of (H, W) or (H, W, C) uint8 pixels, as the loaders compute them.

    The value of a pixel depends only on the integer sum of the channels it
    averages, so a lookup table over the possible sums gives the loaders'
    double-precision results exactly at one byte of work per pixel.
    """
    has_alpha = pixels.ndim == 3 and pixels.shape[2] == 4
    if pixels.ndim == 2:
        channels = pixels[:, :, np.newaxis]
    elif meta.mode == "trinary" or not has_alpha:
        channels = pixels  # trinary averages alpha in too (ROS 1 and humble)
    else:
        channels = pixels[:, :, :3]
    n = channels.shape[2]
    sums = channels[:, :, 0].astype(np.uint16)
    for k in range(1, n):
        sums += channels[:, :, k]
    table, between = _value_table(n, meta)
    grid = table[sums]
    if meta.mode == "scale" and has_alpha:
        # ROS 1: a fully transparent pixel between the thresholds is unknown.
        grid[between[sums] & (pixels[:, :, 3] == 0)] = -1
    return grid


_SIGNATURES = ((b"\x89PNG\r\n\x1a\n", "a PNG image"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
               (b"\xff\xd8\xff", "a JPEG image"), (b"P5", "a PGM image"), (b"P2", "a PGM image"),
               (b"PK\x03\x04", "a ZIP archive (a .npz model?)"), (b"GIF8", "a GIF image"))


#: a map YAML is a few hundred bytes; anything this size is not one
MAX_YAML_BYTES = 1 << 20
#: YAML aliases and nesting a map file may use (map_server files use none): bounds "billion laughs"
MAX_YAML_ALIASES, MAX_YAML_DEPTH = 16, 32
#: most values a map YAML may hold, aliases expanded (vinemap's own: about 40)
MAX_YAML_NODES = 10_000


def check_yaml_shape(where: str, text: bytes) -> None:
    """Refuse YAML whose aliases or nesting could blow up when it is constructed (before constructing it)."""
    aliases = 0
    open_anchors: list = []  # the anchor (or None) of every collection still open
    counts: list = [0]  # nodes (aliases expanded) inside every collection still open, the document first
    sizes: dict = {}  # expanded node count of every anchored node

    def add(n):
        counts[-1] += n
        if sum(counts) > MAX_YAML_NODES:
            raise MapFormatError(f"{where}: over {MAX_YAML_NODES} YAML values (aliases expanded); a map YAML "
                                 f"holds a few dozen")

    try:
        for event in yaml.parse(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
            if isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > MAX_YAML_ALIASES:
                    raise MapFormatError(f"{where}: more than {MAX_YAML_ALIASES} YAML aliases (*name); a map YAML "
                                         f"needs none")
                if event.anchor in open_anchors:
                    raise MapFormatError(f"{where}: the YAML alias *{event.anchor} refers to itself")
                add(sizes.get(event.anchor, 1))
            elif isinstance(event, yaml.ScalarEvent):
                if event.anchor is not None:
                    sizes[event.anchor] = 1
                add(1)
            elif isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                open_anchors.append(event.anchor)
                counts.append(1)
                if len(open_anchors) > MAX_YAML_DEPTH:
                    raise MapFormatError(f"{where}: YAML nested over {MAX_YAML_DEPTH} levels; a map YAML is flat")
            elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
                anchor = open_anchors.pop()
                n = counts.pop()
                if anchor is not None:
                    sizes[anchor] = n
                add(n)
    except yaml.YAMLError:
        return  # reported, with its line, by the parse that follows


def _binary_kind(data: bytes) -> str | None:
    """What a file that should be YAML is, when its first bytes say it is something else."""
    for sig, kind in _SIGNATURES:
        if data.startswith(sig):
            return kind
    return None


def read_map(yaml_path: str | os.PathLike, *, allow_outside: bool = False) -> OccupancyMap:
    """Read a ``map_server`` map (YAML + image) into an :class:`OccupancyMap`.

    Any ``map_server`` map is read, not only vinemap's, with the semantics of
    the ROS 1 ``map_server`` and nav2 humble loaders.  A map replaced while
    it is read (``build --overwrite`` removes the old image right after the
    new YAML is in place) is read again from its new YAML.

    Parameters
    ----------
    yaml_path : path-like
        The map YAML file.  It is parsed with ``yaml.safe_load``.
    allow_outside : bool, optional
        Read an image whose path resolves outside the YAML file's folder
        (after following symbolic links).  Refused by default so that a map
        folder is self-contained.

    Returns
    -------
    OccupancyMap
        The grid in image order (row 0 = top row of the image).

    Raises
    ------
    MapFormatError
        The YAML is missing, unparsable or not a mapping; a required key is
        missing or has a bad value (the message names the file and the key,
        e.g. ``"maps/x.yaml: missing required key 'resolution'"``); the
        image is missing, outside the folder, unreadable or unsupported.

    Notes
    -----
    - The image path is relative to the YAML file's folder (absolute paths
      are used as they are).  PGM (P2/P5), PPM, PNG, BMP and what else OpenCV
      decodes are read.  Only 8-bit images are supported: 16-bit images,
      1-bit PBMs and palette PNGs (read differently by ROS 1 and nav2) are
      refused.  A PGM with maxval below 255 is stretched to 0..255 as SDL_image
      (ROS 1) does.
    - A pixel's value is the mean of its channels; in ``trinary`` mode an
      alpha channel is averaged in as well (ROS 1 and humble do this "to
      preserve existing behavior"); nav2 jazzy and later use luma instead, so
      colour images may load differently there.  With ``negate: 0`` the
      occupancy probability is ``p = (255 - value) / 255``, with ``negate: 1``
      ``p = value / 255``.
    - ``trinary``: ``p > occupied_thresh`` -> 100, ``p < free_thresh`` -> 0,
      else -1 (strict comparisons, ROS 1 and humble; nav2 jazzy compares
      inclusively).  The canonical pixel values 0 / 254 / 205 with thresholds
      0.65 / 0.196 give the same result in all loaders.
    - ``scale`` (ROS 1): as trinary outside the thresholds; in between,
      ``trunc(99 * (p - free_thresh) / (occupied_thresh - free_thresh))``,
      or -1 where an alpha channel is 0.  Only the colour channels are
      averaged.  nav2 rounds ``100 * ratio`` instead and treats any
      non-opaque pixel as unknown.
    - ``raw``: the (negated, with ``negate: 1``, as ROS 1 does) channel mean
      truncated to an integer; values 0..100 are kept and any other value
      becomes -1 (as nav2 does; ROS 1 would wrap values over 127 into int8,
      which agrees only for 255 -> -1).
    - Numbers may be given as strings that C++ parses (``resolution: 1e-2``,
      which PyYAML leaves a string); `negate` must be the integer 0 or 1
      (ROS 1 refuses ``true``).  Keys other than the standard ones are kept
      in ``metadata.extras``.
    """
    yaml_path = Path(yaml_path)
    for attempt in range(3):
        before = _identity(yaml_path)
        try:
            return _read_map_once(yaml_path, allow_outside)
        except _ImageMissing:
            # a writer (vinemap build --overwrite) replaced the YAML and removed the image it named since
            # this read opened the YAML: read the new YAML; a YAML that did not change names a missing image
            if attempt == 2 or before is None or _identity(yaml_path) in (None, before):
                raise
    raise AssertionError("unreachable")  # pragma: no cover


def _identity(path: Path):
    """What changes when a file is replaced (a new inode) or rewritten, or None when it is not there."""
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_mtime_ns, st.st_size


def _read_map_once(yaml_path: Path, allow_outside: bool) -> "OccupancyMap":
    where = str(yaml_path)
    try:
        st = yaml_path.stat()
        if stat.S_ISDIR(st.st_mode):
            raise IsADirectoryError
        if not stat.S_ISREG(st.st_mode):  # a FIFO would hang, /dev/zero would never end
            raise MapFormatError(f"{where}: not a regular file (a device, FIFO or socket), so not a map YAML file")
        if st.st_size > MAX_YAML_BYTES:
            raise MapFormatError(f"{where}: {st.st_size} bytes, over the {MAX_YAML_BYTES}-byte limit for a map "
                                 f"YAML file")
        text = yaml_path.read_bytes()[: MAX_YAML_BYTES + 1]
    except FileNotFoundError:
        raise MapFormatError(f"{where}: map YAML file not found") from None
    except IsADirectoryError:
        raise MapFormatError(f"{where}: is a folder, not a map YAML file") from None
    except OSError as exc:
        raise MapFormatError(f"{where}: cannot read ({exc.strerror or exc})") from None
    kind = _binary_kind(text)
    if kind:
        raise MapFormatError(f"{where}: this is {kind}, not a map YAML file; pass the map's NAME.yaml "
                             f"(vinemap build writes it beside NAME.pgm)")
    check_yaml_shape(where, text)
    try:
        doc = yaml.safe_load(text)
    except RecursionError:
        raise MapFormatError(f"{where}: YAML nested too deeply (or a self-referencing alias)") from None
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise MapFormatError(f"{where}: not valid YAML ({problem}{at})") from None
    try:
        metadata = MapMetadata.from_dict(doc)
    except MapFormatError as exc:
        raise MapFormatError(f"{where}: {exc}") from None

    folder = yaml_path.parent
    image_path = folder / metadata.image  # an absolute image path replaces folder
    if not allow_outside:
        resolved = image_path.resolve()
        if not resolved.is_relative_to(folder.resolve()):
            raise MapFormatError(
                f"{where}: image: {metadata.image!r} resolves outside the map's folder ({resolved}); "
                "move the image beside the YAML or allow it (vinemap info/plan/check --allow-outside; "
                "read_map(..., allow_outside=True))"
            )
    pixels = _load_pixels(where, image_path)
    grid = _pixels_to_grid(pixels, metadata)
    import logging

    logging.getLogger("vinemap").info("%s: read %s (%d x %d cells, %s m/cell, mode %s)", where, metadata.image,
                                      grid.shape[1], grid.shape[0], metadata.resolution, metadata.mode)
    return OccupancyMap(grid=grid, metadata=metadata, yaml_path=yaml_path)


def map_files(map_or_yaml) -> dict[str, Path]:
    """The files of a map that ``vinemap build`` wrote, from its YAML: ``{"image": ..., "vineyard": ..., ...}``.

    The keys are ``image`` (the PGM) and those of the YAML's ``files:``
    mapping (``vineyard``, ``obstacles``, ``classes``, ``overlay``,
    ``occupancy``, ``rows``, ``rows_geojson``); the paths are beside the
    YAML.  A map without ``files:`` (any other ``map_server`` map) gives its
    image only.

    Raises
    ------
    MapFormatError
        ``files:`` is not a mapping of names to bare file names.

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> d = tempfile.mkdtemp()
    >>> yaml_path, pgm = write_map(np.zeros((2, 2), np.int8), MapMetadata("m.pgm", 1.0, (0, 0, 0)), f"{d}/m")
    >>> sorted(map_files(yaml_path)) == ["image"] and map_files(yaml_path)["image"] == pgm
    True
    """
    m = map_or_yaml if isinstance(map_or_yaml, OccupancyMap) else read_map(map_or_yaml)
    if m.yaml_path is None:
        raise MapFormatError("map_files: this map was not read from a YAML file")
    folder = m.yaml_path.parent
    out = {"image": folder / m.metadata.image}
    files = m.metadata.extras.get("files", {})
    if not isinstance(files, dict) or not all(
            isinstance(k, str) and isinstance(v, str) and v and os.path.basename(v) == v and v not in (".", "..")
            for k, v in files.items()):
        raise MapFormatError(f"{m.yaml_path}: files: should map names to bare file names beside the YAML")
    out.update({k: folder / v for k, v in files.items() if k != "image"})
    return out
