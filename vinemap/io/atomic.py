"""Atomic, all-or-nothing writing of a set of output files.

Each file is first written (and fsynced) to a temporary name in its target
folder, then all are renamed into place in the order given (put the map YAML
last).  A failure, Ctrl-C or SIGTERM while the temporaries are written removes
them and leaves the old files untouched; SIGINT and SIGTERM are held while the
renames run, so they cannot leave new pictures beside an old map.  (A SIGKILL
or a power cut between two renames still could: each rename is atomic on its
own.)  Writers into one folder take turns: an exclusive lock on the folder's
``.vinemap.lock`` (removed when released) is held while a set of files is
written, so two builds into one folder cannot interleave their files;
temporaries left by a killed run are removed by the next write of the same
file.  Errors name the target file.
"""

from __future__ import annotations

import contextlib
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

from ..errors import OutputExistsError, VinemapError

__all__ = ["write_files_atomically", "check_writable_dir"]


@contextlib.contextmanager
def _signals_deferred():
    """Hold SIGINT/SIGTERM while the renames run, so Ctrl-C cannot split a set of files.

    Python runs signal handlers in the main thread whichever thread the signal
    reaches (OpenCV, BLAS and numba keep worker threads), so a recording handler
    defers the signal for the whole process; it is raised again afterwards.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    received = []

    def record(signum, frame):
        received.append(signum)

    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, record)
    except (ValueError, OSError):  # not the main interpreter
        for sig, h in old.items():
            signal.signal(sig, h)
        yield
        return
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        for sig in dict.fromkeys(received):
            signal.raise_signal(sig)


class _Terminated(BaseException):
    """SIGTERM while temporaries are being written."""


@contextlib.contextmanager
def _sigterm_raises():
    """Turn SIGTERM into an exception (main thread only), so temporaries are removed before the process ends."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise _Terminated()

    try:
        old = signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):  # not the main interpreter thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


LOCK_NAME = ".vinemap.lock"


@contextlib.contextmanager
def folder_lock(folder: Path, timeout: float = 120.0):
    """Hold an exclusive lock on ``folder/.vinemap.lock``; wait up to ``timeout`` s for another writer."""
    try:
        import fcntl
    except ImportError:  # no flock (Windows): writers are not serialised
        yield
        return
    path = folder / LOCK_NAME
    deadline = time.monotonic() + timeout
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
        except OSError as exc:
            raise VinemapError(f"{path}: cannot create the folder's lock file ({exc.strerror or exc})") from None
        try:
            while True:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                    break
                except BlockingIOError:
                    if time.monotonic() >= deadline:
                        raise VinemapError(f"{folder}: another vinemap process has been writing into this folder "
                                           f"for {timeout:g} s; try again when it is done") from None
                    time.sleep(0.05)
            # the holder before us removes the file as it lets go: lock the file that is there now
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(path))
            except FileNotFoundError:
                same = False
        except BaseException:
            os.close(fd)
            raise
        if same:
            break
        os.close(fd)
    try:
        yield
    finally:
        try:
            os.unlink(path)  # no lock file is left behind
        except OSError:
            pass
        os.close(fd)


def _remove_stale_temporaries(target: Path) -> None:
    """Temporaries of ``target`` left by a killed run (the caller holds the folder's lock)."""
    import glob

    for stale in target.parent.glob(f".{glob.escape(target.name)}.*.tmp"):
        try:
            stale.unlink()
        except OSError:
            pass


def check_writable_dir(folder: str | os.PathLike, *, create: bool = True) -> Path:
    """Return *folder* as a Path, creating it when asked; raise if not writable.

    With ``create=False`` a missing folder is fine when its nearest existing
    parent is a writable folder (it is created when the files are written),
    so a run that fails before writing leaves no empty folder behind.
    """
    folder = Path(folder)
    if not create and not folder.exists():
        parent = folder.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        if not parent.is_dir():
            raise VinemapError(f"{folder}: cannot create output folder ({parent} is not a folder)")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise VinemapError(f"{folder}: cannot create output folder ({parent} is not writable)")
        return folder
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


def write_files_atomically(files: list[tuple[str | os.PathLike, bytes]], *, overwrite: bool = False,
                           lock_timeout: float = 120.0, remove: tuple = ()) -> list[Path]:
    """Write ``(path, data)`` pairs so that readers see old files or new ones, never a mix.

    Parameters
    ----------
    files : list of (path, bytes)
        Written in this order; put the file a consumer loads first (the map
        YAML) last.
    overwrite : bool
        Replace existing files.  Without it an existing target raises
        :class:`~vinemap.errors.OutputExistsError` before anything is written.
    remove : paths
        Files of an earlier run that no longer belong with the new ones
        (another kind of map's pictures): removed right after the renames,
        with the same signal protection.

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
    folders = sorted({Path(os.path.realpath(t.parent)) for t in targets})
    for folder in folders:
        check_writable_dir(folder)
    try:
        with contextlib.ExitStack() as locks:
            for folder in folders:  # sorted: two writers lock shared folders in the same order
                locks.enter_context(folder_lock(folder, lock_timeout))
            if not overwrite:  # another writer may have finished while this one waited
                for t in targets:
                    if t.exists():
                        raise OutputExistsError(f"{t}: output exists; pass --overwrite to replace it")
            for t in targets:
                _remove_stale_temporaries(t)
            _write_and_rename(targets, [d for _, d in files], [Path(r) for r in remove])
    except _Terminated:  # end as SIGTERM would have, now that no temporary or lock is left behind
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        raise
    return targets


def _write_and_rename(targets: list[Path], datas: list[bytes], remove: list[Path]) -> None:
    temps: list[Path] = []
    target = targets[0]
    try:
        with _sigterm_raises():
            for target, data in zip(targets, datas):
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
            for old in remove:
                target = old
                with contextlib.suppress(FileNotFoundError):
                    old.unlink()
    except BaseException as exc:
        for tmp in temps:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        if isinstance(exc, OSError):
            raise VinemapError(f"{target}: cannot write ({exc.strerror or exc})") from None
        raise
