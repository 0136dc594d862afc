"""Exception hierarchy of vinemap.

Every error vinemap raises on purpose derives from :class:`VinemapError`; most
also derive from the matching builtin (as rasterio's errors do), so callers may
catch either.  The command line turns a :class:`VinemapError` into a one-line
message and a non-zero exit status; :class:`UsageError` maps to exit status 2.
"""

from __future__ import annotations

import math

__all__ = [
    "VinemapError",
    "UsageError",
    "ImageReadError",
    "MaskError",
    "ModelError",
    "ModelNotFoundError",
    "MapFormatError",
    "NoPathError",
    "OutputExistsError",
    "NavigabilityError",
]


class VinemapError(Exception):
    """Root of every error vinemap raises on purpose."""


class UsageError(VinemapError, ValueError):
    """Bad combination or value of user options (exit status 2 on the CLI)."""


class ImageReadError(VinemapError, OSError):
    """A tile could not be read or is not a supported image."""


class MaskError(VinemapError, ValueError):
    """A label mask does not match its tile or holds unknown labels."""


class ModelError(VinemapError, ValueError):
    """A model file is corrupt, edited, from another version or inconsistent."""


class ModelNotFoundError(ModelError, FileNotFoundError):
    """A model file does not exist."""


class MapFormatError(VinemapError, ValueError):
    """A map YAML or image is malformed (names the bad key)."""


class NoPathError(VinemapError):
    """No collision-free path exists (or none was found) between start and goal."""


class OutputExistsError(VinemapError, FileExistsError):
    """An output file exists and ``overwrite`` was not requested."""


class NavigabilityError(VinemapError, AssertionError):
    """A map failed a navigability check (``vinemap check`` / ``assert_navigable``)."""


def finite(value) -> bool:
    """math.isfinite that says False for integers too large for a float (a 400-digit JSON or YAML number)."""
    try:
        return math.isfinite(value)
    except (OverflowError, TypeError):
        return False


def rule_from_mapping(cls, d, what: str):
    """``cls(**d)`` for a frozen dataclass of rule parameters read from a file: ValueError (naming
    ``what``) unless ``d`` is a mapping of known field names; the dataclass checks the values."""
    import dataclasses

    if not isinstance(d, dict):
        raise ValueError(f"{what} rule must be a mapping, not {type(d).__name__}")
    extra = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
    if extra:
        raise ValueError(f"unknown {what} rule key(s): {', '.join(map(str, extra))}")
    return cls(**d)
