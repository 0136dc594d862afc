"""Atomic, all-or-nothing writing of a set of output files.

Each file is first written (and fsynced) to a temporary name in its target
folder, then all are renamed into place in the order given (put the map YAML
last).  A failure, Ctrl-C or SIGTERM while the temporaries are written removes
them and leaves the old files untouched; SIGINT and SIGTERM are held while the
renames run (a Ctrl-C held while a map's YAML was renamed is not raised: that
map is committed; see :func:`take_interrupt`).  A SIGKILL or a power cut between two renames could still leave
a mix, as each rename is atomic on its own, so maps are written with
:func:`write_map_set`: their files have generation-tagged names and the YAML
that names them is renamed last, the one commit point.  Writers into one folder take turns: an exclusive lock on the folder's
``.vinemap.lock`` (removed when released) is held while a set of files is
written, so two builds into one folder cannot interleave their files;
temporaries left by a killed run are removed by the next write of the same
file.  Errors name the target file.
"""

from __future__ import annotations

import contextlib
import glob
import os
import signal
import tempfile
import threading
import time
from pathlib import Path

from ..errors import OutputExistsError, VinemapError

__all__ = ["write_files_atomically", "write_map_set", "remove_map_set", "generation_tag", "check_writable_dir"]


#: a Ctrl-C held while a map set's YAML was renamed into place: the map was committed, so the writer returned
#: normally; :func:`take_interrupt` tells (and forgets) it
_INTERRUPTED_AFTER_COMMIT = []


def take_interrupt() -> bool:
    """Whether a Ctrl-C (SIGINT) arrived while a map's files were renamed and the map was committed anyway;
    cleared by the call.  A command with more to do than that map raises KeyboardInterrupt then; one whose
    map was its last step reports the map (it is whole) and says it was interrupted after it."""
    held = bool(_INTERRUPTED_AFTER_COMMIT)
    _INTERRUPTED_AFTER_COMMIT.clear()
    return held


@contextlib.contextmanager
def _signals_deferred(state: dict | None = None):
    """Hold SIGINT/SIGTERM while the renames run, so Ctrl-C cannot split a set of files.

    Python runs signal handlers in the main thread whichever thread the signal
    reaches (OpenCV, BLAS and numba keep worker threads), so a recording handler
    defers the signal for the whole process; it is raised again afterwards,
    except a SIGINT once ``state["committed"]`` is set (a map's YAML is in
    place): that one is noted for :func:`take_interrupt` instead, so a
    committed map is not reported as interrupted.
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
            if sig == signal.SIGINT and state is not None and state.get("committed"):
                _INTERRUPTED_AFTER_COMMIT.append(sig)
                continue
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
#: (real folder, thread) -> how many times that thread holds the folder's lock: a thread that holds it (a
#: sheet build, for all its sheets and its index) takes it again without waiting for itself
_HELD: dict = {}


@contextlib.contextmanager
def folder_lock(folder: Path, timeout: float = 120.0):
    """Hold an exclusive lock on ``folder/.vinemap.lock``; wait up to ``timeout`` s for another writer.

    Re-entrant within a thread: a nested hold of the same folder's lock is free."""
    key = (os.path.realpath(folder), threading.get_ident())
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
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
    _HELD[key] = 1
    try:
        yield
    finally:
        del _HELD[key]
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


def _missing_folders(folder: Path) -> list[Path]:
    """``folder`` and those of its parents that do not exist yet, deepest first."""
    missing = []
    f = Path(os.path.abspath(folder))
    while not os.path.lexists(f) and f != f.parent:
        missing.append(f)
        f = f.parent
    return missing


def _remove_empty_folders(folders: list[Path]) -> None:
    """Remove, deepest first, the folders a failed write created, if they are still empty (rmdir refuses
    a folder that holds anything: another writer's files stay)."""
    for f in folders:
        try:
            os.rmdir(f)
        except OSError:
            return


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
    made = [m for folder in folders for m in _missing_folders(folder)]
    try:
        for folder in folders:
            check_writable_dir(folder)
        _write_files_locked(files, targets, folders, overwrite, lock_timeout, remove)
    except BaseException:  # a failed write leaves no empty folder behind
        _remove_empty_folders(sorted(set(made), key=lambda f: -len(f.parts)))
        raise
    return targets


def _write_files_locked(files, targets, folders, overwrite, lock_timeout, remove) -> None:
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


def _fsync_dir(folder: Path) -> None:
    """Make the renames in ``folder`` durable (no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_and_rename(targets: list[Path], datas: list[bytes], remove: list[Path], *,
                      commit: bool = False) -> None:
    """Write temporaries, then rename them into place in order; on failure remove what this call created.

    With ``commit`` the last target is the commit point (a map YAML naming
    the others): the folder is fsynced before and after its rename, and a
    failure to remove a superseded file after it is ignored.
    """
    temps: list[Path] = []
    created: list[Path] = []
    target = targets[0]
    committed = False
    state: dict = {}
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
        with _signals_deferred(state if commit else None):
            for i, (tmp, target) in enumerate(zip(temps, targets)):
                if commit and i == len(targets) - 1:
                    _fsync_dir(target.parent)
                existed = os.path.lexists(target)
                os.replace(tmp, target)
                if not existed:
                    created.append(target)
            committed = state["committed"] = True
            if commit:
                _fsync_dir(targets[-1].parent)
            for old in remove:
                target = old
                try:
                    old.unlink()
                except FileNotFoundError:
                    pass
                except OSError:
                    if not commit:
                        raise
    except BaseException as exc:
        for tmp in temps:
            try:
                tmp.unlink()
            except FileNotFoundError:
                pass
        if not committed:  # files this call put under new names would be orphans: take them back
            for path in created:
                with contextlib.suppress(OSError):
                    path.unlink()
        if isinstance(exc, OSError):
            raise VinemapError(f"{target}: cannot write ({exc.strerror or exc})") from None
        raise


# ------------------------------------------------------------------ map sets
#: the tag of a map's generation: 8 hex digits of the SHA-256 of its files (the YAML excepted)
TAG_DIGITS = 8


def _generation_pattern(name: str):
    import re

    # NAME.TAG.pgm, NAME.TAG.wld, NAME.TAG_vineyard.png, NAME.TAG_vineyard.pgw, NAME.TAG_mosaic.vrt, ...: only
    # the extensions a map's files have, never a YAML (NAME.TAG.yaml is another map, named "NAME.TAG")
    return re.compile(rf"{re.escape(name)}\.[0-9a-f]{{{TAG_DIGITS}}}(?:_[a-z][a-z_]*)?"
                      rf"(?:\.(?:{'|'.join(_GENERATION_EXTENSIONS)}))+")


#: the extensions of a map's tagged files (pictures, grids, vectors, GIS sidecars), never ``yaml``
_GENERATION_EXTENSIONS = ("pgm", "png", "pgw", "wld", "prj", "aux", "xml", "geojson", "vrt", "tif")


def generation_tag(parts: list[tuple[str, bytes]]) -> str:
    """The generation tag of a map's files: identical files give the same tag (and the same names)."""
    import hashlib

    h = hashlib.sha256()
    for suffix, data in parts:
        h.update(f"{suffix}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()[:TAG_DIGITS]


def _read_yaml(yaml_path: Path) -> dict | None:
    """An existing map YAML or sheet index, parsed (bounded, shape-checked as read_map does), or None."""
    try:
        if not yaml_path.is_file() or yaml_path.stat().st_size > (1 << 20):
            return None
        text = yaml_path.read_bytes()
    except OSError:
        return None
    import yaml

    from ..errors import MapFormatError
    from .mapfile import check_yaml_shape

    try:
        check_yaml_shape(str(yaml_path), text)
        doc = yaml.safe_load(text)
    except (MapFormatError, yaml.YAMLError, RecursionError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def _yaml_image(yaml_path: Path) -> str | None:
    """The ``image:`` value of an existing map YAML, or None."""
    doc = _read_yaml(yaml_path)
    image = doc.get("image") if doc else None
    return image if isinstance(image, str) else None


def _tags_named(yaml_path: Path, name: str) -> set[str]:
    """The generation tags of the files a YAML names (``image:`` and ``files:``) that are vinemap's files of
    map ``name`` (``NAME.TAG.pgm``, ``NAME.TAG_vineyard.png``, ...): a sheet index names no image, only
    pictures; a name may hold a quote or a newline, which the YAML escapes."""
    doc = _read_yaml(yaml_path)
    if not doc:
        return set()
    files = doc.get("files")
    named = [doc.get("image")] + (list(files.values()) if isinstance(files, dict) else [])
    pattern = _generation_pattern(name)
    return {v[len(name) + 1:len(name) + 1 + TAG_DIGITS] for v in named
            if isinstance(v, str) and pattern.fullmatch(v)}


def _pending_tags(pending: Path) -> set[str]:
    import re

    try:
        if not pending.is_file() or pending.stat().st_size > 4096:
            return set()
        words = pending.read_text(encoding="ascii", errors="replace").split()
    except OSError:
        return set()
    return {w for w in words if re.fullmatch(rf"[0-9a-f]{{{TAG_DIGITS}}}", w)}


def _write_pending(pending: Path, tags: set[str]) -> None:
    """Record the generations this write may leave behind (durably, before writing them)."""
    pending.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=pending.name + ".", suffix=".tmp", dir=pending.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write("\n".join(sorted(tags)) + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, pending)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_map_set(folder: str | os.PathLike, name: str, parts: list[tuple[str, bytes]], make_yaml, *,
                  overwrite: bool = False, lock_timeout: float = 120.0, legacy: tuple[str, ...] = ()) -> list[Path]:
    """Write a map (its image, pictures, vectors) and its YAML so the folder always holds one whole map.

    Every file but the YAML is written under a name tagged with its
    generation (``NAME.TAG.pgm``, ``NAME.TAG_vineyard.png``, ...), which no
    earlier map uses unless its bytes are identical; they are renamed into
    place first, then the YAML that names them (``image:`` and ``files:``) is
    renamed over the old one: that rename is the commit point.  Until it, the
    old YAML and the old files it names are untouched; after it, the new YAML
    names new files that are all in place.  A failure before it removes the
    new files; a kill leaves them as orphans, removed by the next write of
    this map, as are the superseded generation's files right after the commit.

    Parameters
    ----------
    parts : list of (suffix, bytes)
        The files besides the YAML, e.g. ``(".pgm", pgm)``, ``("_vineyard.png", png)``.
    make_yaml : callable
        ``make_yaml({suffix: file name})`` -> the YAML's bytes.
    legacy : suffixes
        Untagged names of earlier versions (``".pgm"`` for ``NAME.pgm``),
        removed with the superseded generation when overwriting.

    Returns
    -------
    paths : list of Path
        The parts' final paths, then the YAML's.
    """
    folder = Path(folder)
    tag = generation_tag(parts)
    names = {suffix: f"{name}.{tag}{suffix}" for suffix, _ in parts}
    yaml_path = folder / f"{name}.yaml"
    yaml_bytes = make_yaml(dict(names))

    def refuse_existing():
        if not overwrite and os.path.lexists(yaml_path):
            raise OutputExistsError(f"{yaml_path}: output exists; pass --overwrite to replace it")

    refuse_existing()
    made = _missing_folders(folder)
    try:
        check_writable_dir(folder)
        return _write_map_set_locked(folder, name, parts, names, tag, yaml_path, yaml_bytes, refuse_existing,
                                     lock_timeout, overwrite, legacy)
    except BaseException:  # a failed write leaves no empty folder behind
        _remove_empty_folders(made)
        raise


def _write_map_set_locked(folder, name, parts, names, tag, yaml_path, yaml_bytes, refuse_existing, lock_timeout,
                          overwrite, legacy) -> list[Path]:
    real = Path(os.path.realpath(folder))
    targets = [folder / n for n in names.values()] + [yaml_path]
    try:
        with folder_lock(real, lock_timeout):
            refuse_existing()  # another writer may have finished while this one waited
            # Only this map's own generations are removed: the tag its YAML names now, and the tags of
            # runs that did not finish (recorded in a hidden pending file before anything is written), never
            # files that merely look tagged (a user's "field.20240612.png", another map's "field.20240612")
            pending = folder / f".{name}.vinemap-pending"
            own = _tags_named(yaml_path, name) | _pending_tags(pending)
            old_image = _yaml_image(yaml_path)
            pattern = _generation_pattern(name)
            old = {p.name for p in folder.iterdir()
                   if pattern.fullmatch(p.name) and p.name[len(name) + 1:len(name) + 1 + TAG_DIGITS] in own
                   } if folder.is_dir() else set()
            if overwrite and old_image == f"{name}.pgm":  # a map of an earlier version: its untagged files
                old |= {f"{name}{suffix}" for suffix in legacy}
            superseded = [folder / n for n in sorted(old - set(names.values()))]
            for t in targets:
                _remove_stale_temporaries(t)
            for stale in folder.glob(f"{glob.escape(pending.name)}.*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()
            before = pending.read_bytes() if pending.is_file() else None
            try:
                _write_pending(pending, own | {tag})
            except OSError as exc:
                raise VinemapError(f"{yaml_path}: cannot write ({exc.strerror or exc})") from None
            try:
                _write_and_rename(targets, [d for _, d in parts] + [yaml_bytes],
                                  [p for p in superseded if os.path.lexists(p)], commit=True)
            except BaseException:  # nothing of this write is left: the pending record goes back as it was
                with contextlib.suppress(OSError):
                    if before is None:
                        pending.unlink()
                    else:
                        _write_pending(pending, set(before.decode("ascii", "replace").split()))
                raise
            with contextlib.suppress(OSError):
                pending.unlink()
    except _Terminated:
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTERM)
        raise
    return targets


def remove_map_set(folder: str | os.PathLike, name: str, *, lock_timeout: float = 120.0) -> list[Path]:
    """Remove map ``name`` of ``folder`` that vinemap wrote: its YAML first (so no reader finds a YAML whose
    files are gone), then the files of its own generations (those its YAML names, and those of runs that did
    not finish) and its pending record.  Files that merely look tagged, and other maps, stay.  Used when a map
    is rebuilt in another form (a single map as sheets, a sheet layout with fewer sheets).

    Returns the paths removed."""
    folder = Path(folder)
    yaml_path = folder / f"{name}.yaml"
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    with folder_lock(Path(os.path.realpath(folder)), lock_timeout):
        pending = folder / f".{name}.vinemap-pending"
        own = _tags_named(yaml_path, name) | _pending_tags(pending)
        if not own:  # not one of vinemap's maps (or already gone): nothing is touched
            return removed
        pattern = _generation_pattern(name)
        files = [p for p in folder.iterdir()
                 if pattern.fullmatch(p.name) and p.name[len(name) + 1:len(name) + 1 + TAG_DIGITS] in own]
        with _signals_deferred():
            for p in [yaml_path, *sorted(files), pending]:
                try:
                    p.unlink()
                    removed.append(p)
                except FileNotFoundError:
                    pass
                except OSError:
                    pass  # a file that cannot go is left, as a superseded generation's is
            _fsync_dir(folder)
    return removed
