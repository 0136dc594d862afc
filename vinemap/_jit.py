"""Say so when a run has to compile numba kernels (the first run on a machine), instead of pausing silently.

The kernels are compiled with ``cache=True``: the first run on a machine (or
after an upgrade) compiles them, a few seconds each, and writes them to
numba's cache (the package's ``__pycache__``, or numba's per-user cache
where that is not writable; ``NUMBA_CACHE_DIR`` moves it); later runs load
them.  :func:`note_compile` logs one ``note:`` line before a cold compile.
"""

from __future__ import annotations

import logging
import os

log = logging.getLogger("vinemap")

#: log level of notes: shown by default, hidden by -q (between INFO and WARNING)
NOTE = 25
logging.addLevelName(NOTE, "note")

_noted: set[str] = set()


def cache_is_cold(*dispatchers) -> bool:
    """Whether any of these numba dispatchers is neither compiled in this process nor in numba's cache."""
    for d in dispatchers:
        if getattr(d, "signatures", None):
            continue
        cache = getattr(d, "_cache", None)
        index = getattr(getattr(cache, "_cache_file", None), "_index_path", None)
        if index is not None and not os.path.exists(index):
            return True
    return False


def note_compile(what: str, *dispatchers) -> None:
    """Log once per process, before first use, when ``what``'s kernels must be compiled."""
    if what in _noted:
        return
    _noted.add(what)
    if cache_is_cold(*dispatchers):
        log.log(NOTE, "compiling %s for this machine (first run only: a few seconds; numba caches the result)",
                what)
