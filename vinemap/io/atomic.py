"""Atomic, all-or-nothing writing of a set of output files.

Each file is first written (and fsynced) to a temporary name in its target
folder, then all are renamed into place in the order given (put the map YAML
last).  A failure or an interrupt while the temporaries are written leaves the
old files untouched; SIGINT and SIGTERM are held while the renames run, so
Ctrl-C cannot leave new pictures beside an old map.  (A power cut between two
renames still could: each rename is atomic on its own.)
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
from pathlib import Path

from ..errors import OutputExistsError, VinemapError

__all__ = ["write_files_atomically", "check_writable_dir"]


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT/SIGTERM while the renames run, so Ctrl-C cannot split a set of files."""
    if threading.current_thread() is not threading.main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    held = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def check_writable_dir(folder: str | os.PathLike, *, create: bool = True) -> Path:
    """Return *folder* as a Path, creating it when asked; raise if not writable."""
    folder = Path(folder)
    try:
        if create:
            folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise VinemapError(f"{folder}: cannot create output folder ({exc.strerror or exc})") from None
    if not folder.is_dir():
        raise VinemapError(f"{folder}: output path is not a folder")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise VinemapError(f"{folder}: output folder is not writable")
    return folder


def write_files_atomically(files: list[tuple[str | os.PathLike, bytes]], *, overwrite: bool = False) -> list[Path]:
    """Write ``(path, data)`` pairs so that readers see old files or new ones, never a mix.

    Parameters
    ----------
    files : list of (path, bytes)
        Written in this order; put the file a consumer loads first (the map
        YAML) last.
    overwrite : bool
        Replace existing files.  Without it an existing target raises
        :class:`~vinemap.errors.OutputExistsError` before anything is written.

    Returns
    -------
    paths : list of Path
        The final paths, in order.
    """
    targets = [Path(p) for p, _ in files]
    if not overwrite:
        for t in targets:
            if t.exists():
                raise OutputExistsError(f"{t}: output exists; pass --overwrite to replace it")
    for folder in {t.parent for t in targets}:
        check_writable_dir(folder)
    temps: list[Path] = []
    try:
        for target, (_, data) in zip(targets, files):
            fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
            temps.append(Path(tmp))
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.chmod(tmp, 0o644)
        with _signals_deferred():
            for tmp, target in zip(temps, targets):
                os.replace(tmp, target)
    except BaseException:
        for tmp in temps:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        raise
    return targets
