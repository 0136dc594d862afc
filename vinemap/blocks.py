"""Maps built block by block: square blocks with halos, in this process or as dask.distributed tasks.

A raster larger than one block is cut into ``block_size`` x ``block_size``
pixel blocks on a grid anchored at its upper-left corner.  Each block is
segmented (and, for the default map, fused into obstacle probabilities) from
a window that adds a *halo* on each side, as wide as the descriptors and the
fusion stage's cues reach (:func:`block_halo`), so a block's cells do not see
where the raster was cut; then only its own cells are kept.  The working
memory is that of one window, whatever the raster's size.

A block's result is a function of the raster's pixels in its window and of
the block grid alone: the same raster read as one file, as a mosaic of
tiles or through a VRT, on one process or on any number of dask workers,
gives the same bytes.  The block grid barely matters either: every kernel
works in whole-raster coordinates (LBP samples, the SVM's work units and
column tiles, the fusion stage's 1 m cells, 2 x 2 averages and 16 m
periodicity grid), so a block's cells see what they would see in the whole
raster; only the float32 running sums of the SVM restart at a window's edge
instead of at the whole raster's 256-row unit or 512-column tile, which moves
the SVM's probabilities in the halo by up to ~2e-4 and the fusion stage's
features of the block's own cells by up to ~4e-6 (measured on the sample).
A cell whose score sits on a tree split or a rule's edge can flip: with
blocks of 512 px, 1 of pnoa_0398_3-1_0's 1,051,170 cells did (its orchards
are cut by the blocks), none on the other real tiles and the sample, where a
few obstacle-heatmap pixels moved by one level (``scripts/check_blocks.py``).  With ``--vineyard-only``, whose 16 px smoothing reads that part
of the halo, 59 pixels of one tile's heatmap moved by one or two of 1024
levels (its grid did not change).  A raster that fits one block is processed whole.

Dask: :func:`dask_client` opens a client on an existing scheduler or on a
local cluster of worker processes (loopback only); :func:`map_blocks` submits
one task per block, at most a few per worker at a time.  Rasters opened from
files travel as their paths (the workers read their own windows, so the
files must be on storage every worker sees); tiles in memory send each
task its window.  Models travel as their ``.npz`` bytes and are loaded on
the workers by the same checking loaders as on the command line.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import UsageError, VinemapError

__all__ = ["BLOCK_SIZE", "Block", "BlockResult", "plan_blocks", "block_halo", "run_block", "map_blocks",
           "dask_client"]

log = logging.getLogger("vinemap")

#: default block side (pixels): a 3072 px block with its halos (3584 px windows) needs about 0.6-0.7 GB
BLOCK_SIZE = 3072
#: block sides are multiples of this many pixels: the SVM kernel's column tiles and work units
#: (``vinemap.segment.TILE_COLS``, ``UNIT_ROWS``) start at blocks' edges
BLOCK_ALIGN = 512
#: halos are multiples of this many pixels, so the fusion stage's grids (1 m cells, the image averaged
#: 2 x 2, the row-periodicity windows every 16 m) fall on the same pixels in every window
ALIGN = 64
#: how far (m) the fusion stage's cues reach beyond a cell: the 30 m means and the 32 m periodicity
#: windows on their 16 m grid, averaged over 16 m (about 34 m), with a margin
FUSION_REACH_M = 48.0


def block_align(model, traversability=None) -> int:
    """Pixels that block sides and halos are multiples of: :data:`ALIGN` at the shipped 0.25 m, more where
    a finer model's 16 m periodicity grid spans more pixels."""
    if traversability is None:
        return ALIGN
    res = model.gsd * 2  # the fusion stage's image cues are on the image averaged 2 x 2
    win = 1 << max(5, int(round(math.log2(32.0 / res))))  # vinemap.rows._periodic_windows_at
    return math.lcm(ALIGN, win, 2 * traversability.cell)  # its stride (win / 2) in full pixels


def block_halo(model, traversability=None) -> int:
    """Pixels of context a block's window needs on each side (a multiple of :func:`block_align`)."""
    from .descriptors import LBP_HALO
    from .segment import smoothing_radius

    svm = max(model.windows) // 2 + 1 + LBP_HALO  # a pixel's descriptor window and its LBP samples
    if traversability is None:
        need = svm + smoothing_radius(model)
    else:
        need = max(svm + 8 * traversability.cell, int(math.ceil(FUSION_REACH_M / model.gsd)))
        for rule in (getattr(traversability, "tracks", None), getattr(traversability, "structures", None)):
            if rule is not None:  # the track rule reads farther (about 58 m), the structure rule a whole blob
                need = max(need, int(math.ceil(rule.reach_m / model.gsd)))
    align = block_align(model, traversability)
    return -(-need // align) * align


@dataclass(frozen=True)
class Block:
    """One block: its own ``rows``/``cols`` (start, stop) and the ``window`` (r0, r1, c0, c1) it is computed
    from (its cells plus the halo, clipped to the raster)."""

    index: int
    rows: tuple[int, int]
    cols: tuple[int, int]
    window: tuple[int, int, int, int]

    @property
    def pixels(self) -> int:
        return (self.rows[1] - self.rows[0]) * (self.cols[1] - self.cols[0])


def plan_blocks(shape: tuple[int, int], block_size: int = BLOCK_SIZE, halo: int = 0,
                align: int = BLOCK_ALIGN) -> list[Block]:
    """The blocks of an (H, W) raster, row by row; one block (the whole raster, no halo) when it fits."""
    H, W = shape
    if block_size < align or block_size % align:
        raise UsageError(f"--block-size == {block_size}, must be a positive multiple of {align} px")
    if H <= block_size and W <= block_size:
        return [Block(0, (0, H), (0, W), (0, H, 0, W))]
    out = []
    for a in range(0, H, block_size):
        b = min(H, a + block_size)
        for c in range(0, W, block_size):
            d = min(W, c + block_size)
            out.append(Block(len(out), (a, b), (c, d), (max(0, a - halo), min(H, b + halo),
                                                        max(0, c - halo), min(W, d + halo))))
    return out


@dataclass
class BlockResult:
    """A block's share of the map: its cells of the grid, of the pictures and of the GIS rasters."""

    index: int
    grid: np.ndarray  # (rows, cols) int8, before speck removal
    pictures: dict = field(default_factory=dict)  # key -> its part of the subsampled picture
    rasters: dict = field(default_factory=dict)  # --gis: key -> (rows, cols) uint8
    any_valid: bool = False
    seconds: float = 0.0


def _steps(start: int, stop: int, step: int) -> slice:
    """The local slice of [start, stop) that falls on the picture's pixels (raster index % step == 0)."""
    return slice((-start) % step, stop - start, step)


def run_block(read_window, model, traversability, opts, block: Block, step: int = 1, *,
              n_jobs: int | None = None, progress=None) -> BlockResult:
    """Segment one block's window and keep its own cells: grid, picture parts (every ``step``-th pixel of the
    raster) and, with ``opts.gis``, its uint8 rasters.

    ``read_window(r0, r1, c0, c1) -> (rgb, valid)`` reads the raster; ``model``
    is the SVM, ``traversability`` the fusion stage or None (the map from the
    model alone, as :func:`vinemap.pipeline.build_map` documents).
    """
    from .occupancy import FREE, OCCUPIED, UNKNOWN
    from .pipeline import OVERLAY_STEP, _occupancy
    from .render import heatmap_index
    from .segment import Segmentation, segment_image

    t0 = time.perf_counter()
    wr0, wr1, wc0, wc1 = block.window
    (a, b), (c, d) = block.rows, block.cols
    image, valid = read_window(wr0, wr1, wc0, wc1)
    core = (slice(a - wr0, b - wr0), slice(c - wc0, d - wc0))
    # the fusion stage reads the unsmoothed probabilities
    svm = model if traversability is None else replace(model, smooth_sigma=0.0)
    seg = segment_image(image, svm, valid=valid, n_jobs=n_jobs, progress=progress, origin=(wr0, wc0))
    pv = None
    if traversability is not None:  # the window's vineyard probability, for the fusion stage's cues
        pv = np.array(seg.vineyard)
    valid_c = np.ascontiguousarray(valid[core])
    seg = Segmentation(seg.probabilities[(slice(None),) + core], model.classes, valid_c)
    labels, confidence = seg.labels_and_confidence()
    sl = (_steps(a, b, step), _steps(c, d, step))
    so = (_steps(a, b, step * OVERLAY_STEP), _steps(c, d, step * OVERLAY_STEP))
    # palette indices (the overlay: RGB, every OVERLAY_STEP-th picture pixel), as build_map's pictures
    # (the overlay holds the tile's pixels: build_map blends the map's classes over them)
    pics = {"vineyard": heatmap_index(seg.vineyard[sl]), "classes": np.ascontiguousarray(labels[sl]),
            "overlay": np.ascontiguousarray(image[core][so])}
    rasters = {}
    if opts.gis:
        p = seg.vineyard
        ok = valid_c & ~np.isnan(p)
        rasters["vineyard"] = np.where(ok, np.rint(np.nan_to_num(p) * 100), 255).astype(np.uint8)
        rasters["classes"] = np.where(valid_c, labels, 255).astype(np.uint8)
    if traversability is None:
        grid = _occupancy(seg, opts, labels, confidence)
        del seg
    else:
        from .traversability import obstacle_probability

        del seg, labels, confidence  # the window's probabilities: only pv is needed from here
        pobs = obstacle_probability(image, pv, traversability, resolution=model.gsd, valid=valid)[core]
        del pv
        grid = np.where(pobs >= np.float32(traversability.threshold), OCCUPIED, FREE).astype(np.int8)
        grid[~valid_c | np.isnan(pobs)] = UNKNOWN  # NaN: no data to decide from
        pics["obstacles"] = heatmap_index(pobs[sl])
        if opts.gis:
            ok = ~np.isnan(pobs)
            rasters["obstacles"] = np.where(ok, np.rint(np.nan_to_num(pobs) * 100), 255).astype(np.uint8)
    return BlockResult(block.index, np.ascontiguousarray(grid, np.int8), pics, rasters, bool(valid_c.any()),
                       time.perf_counter() - t0)


# ------------------------------------------------------------------ running the blocks
def _trim() -> None:
    """Give the heap's free pages back to the system after a block (glibc keeps them otherwise, and the next
    block's peak would come on top)."""
    global _LIBC
    if _LIBC is None:
        import ctypes
        import ctypes.util

        try:
            _LIBC = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _LIBC.malloc_trim  # noqa: B018 - glibc only
        except (OSError, AttributeError):
            _LIBC = False
    if _LIBC:
        _LIBC.malloc_trim(0)


_LIBC = None


def _eta(seconds: float) -> str:
    s = int(round(seconds))
    return f"{s // 60} min {s % 60:02d} s" if s >= 60 else f"{s} s"


def map_blocks(source, model, traversability, opts, blocks: list[Block], step: int = 1, *,
               n_jobs: int | None = None, progress=None, client=None):
    """Yield the :class:`BlockResult` of every block (in the order they finish), in this process or, with a
    dask ``client``, as one task per block; ``progress(done, total)`` counts pixels, and each finished block
    logs (INFO) how long the rest should take."""
    total = sum(bl.pixels for bl in blocks)
    t0 = time.perf_counter()
    done = 0

    def finished(res: BlockResult):
        nonlocal done
        done += blocks[res.index].pixels
        if progress is not None:
            progress(done, total)
        if len(blocks) > 1:
            el = time.perf_counter() - t0
            log.info("block %d/%d done (%.1f s); %d%% of the raster in %s, about %s left", res.index + 1,
                     len(blocks), res.seconds, 100 * done // total, _eta(el), _eta(el * (total - done) / done))

    if client is None:
        for bl in blocks:
            report = None
            if progress is not None and len(blocks) == 1:  # one block: the SVM's own progress
                def report(d, t, px=bl.pixels):
                    progress(done + px * d / max(t, 1), total)
            res = run_block(source.read_window, model, traversability, opts, bl, step, n_jobs=n_jobs,
                            progress=report)
            _trim()
            finished(res)
            yield res
        return
    yield from _dask_blocks(client, source, model, traversability, opts, blocks, step, n_jobs, finished)


def _dask_blocks(client, source, model, traversability, opts, blocks, step, n_jobs, finished):
    import asyncio

    from distributed import as_completed

    from .io.model import model_bytes

    spec = source.spec() if hasattr(source, "spec") else None
    try:
        client.wait_for_workers(1, timeout=WORKER_WAIT_S)
    except (TimeoutError, OSError):
        raise VinemapError(f"no dask worker joined the scheduler within {WORKER_WAIT_S:.0f} s (are the workers "
                           f"started, and pointed at this scheduler?)") from None
    svm = client.scatter(model_bytes(model), broadcast=True)
    fusion = None
    if traversability is not None:
        from .traversability import traversability_bytes

        fusion = client.scatter(traversability_bytes(traversability), broadcast=True)
    pending = list(blocks)

    def in_flight():  # a few tasks per worker thread (workers may join): few windows and results held
        return 2 * max(1, sum(client.nthreads().values()))

    def submit(bl):
        src = spec if spec is not None else source.read_window(*bl.window)
        return client.submit(_block_task, src, svm, fusion, opts, bl, step, n_jobs, pure=False,
                             key=f"vinemap-block-{bl.index}-{os.getpid()}-{time.monotonic_ns()}")

    futures = as_completed([submit(pending.pop(0)) for _ in range(min(in_flight(), len(pending)))])
    try:
        for fut in futures:
            try:
                res = fut.result()
            except VinemapError:
                raise
            except (Exception, asyncio.CancelledError) as exc:  # CancelledError: a BaseException
                raise _task_error(exc) from None
            fut.release()
            while pending and futures.count() < in_flight():
                futures.add(submit(pending.pop(0)))
            finished(res)
            yield res
    finally:
        for fut in list(futures.futures):
            fut.cancel()


def _task_error(exc: BaseException) -> VinemapError:
    import asyncio
    import concurrent.futures

    name = type(exc).__name__
    if isinstance(exc, (asyncio.CancelledError, concurrent.futures.CancelledError)):
        # dask's FutureCancelledError: the cluster dropped the task (a worker killed, the scheduler lost)
        reason = str(getattr(exc, "reason", "") or "unknown")
        reason = reason if len(reason) <= 80 else reason[:77] + "..."
        return VinemapError(f"the dask cluster cancelled a block's task (reason: {reason}): a worker or the "
                            f"scheduler was lost; check the cluster and run the build again")
    if name == "KilledWorker":
        return VinemapError(f"a dask worker died while building a block (out of memory? try a smaller "
                            f"--block-size): {exc}")
    if isinstance(exc, (ModuleNotFoundError, ImportError)):
        return VinemapError(f"a dask worker cannot import vinemap ({exc}): install vinemap-robotics[dask] on "
                            f"every worker")
    if isinstance(exc, FileNotFoundError) or "No such file" in str(exc):
        return VinemapError(f"a dask worker cannot read the raster ({exc}): the rasters must be on storage "
                            f"every worker sees, at the same path")
    return VinemapError(f"a dask task failed: {name}: {exc}")


#: how long a build waits for a first worker on --scheduler (Slurm jobs may still be queued)
WORKER_WAIT_S = 300.0

_WORKER_CACHE: dict = {}


def _cached(key, make):
    if key not in _WORKER_CACHE:
        if len(_WORKER_CACHE) > 8:
            for v in _WORKER_CACHE.values():
                if hasattr(v, "close"):
                    v.close()
            _WORKER_CACHE.clear()
        _WORKER_CACHE[key] = make()
    return _WORKER_CACHE[key]


def _file_state(spec) -> tuple:
    """What a raster's files are now (inode, mtime, size of each): a worker that kept a raster open from an
    earlier build reopens it when a file was replaced or rewritten."""
    paths = spec[1] if isinstance(spec[1], tuple) else (spec[1],)
    out = []
    for p in paths:
        try:
            st = os.stat(p)
            out.append((st.st_ino, st.st_mtime_ns, st.st_size))
        except OSError:
            out.append(None)
    return tuple(out)


def _load_bytes(data: bytes, loader):
    """A model from its .npz bytes, through the same checking loader as a file."""
    import hashlib
    import tempfile

    def make():
        with tempfile.TemporaryDirectory(prefix="vinemap-") as tmp:
            path = os.path.join(tmp, "model.npz")
            with open(path, "wb") as fh:
                fh.write(data)
            return loader(path)

    return _cached(("model", loader.__name__, hashlib.sha256(data).hexdigest()), make)


def _block_task(src, svm: bytes, fusion: bytes | None, opts, block: Block, step: int, n_jobs: int | None):
    """One block on a dask worker."""
    import cv2

    from .io.model import load_model
    from .traversability import load_traversability

    os.environ.setdefault("GDAL_CACHEMAX", "128")  # as the command line (see vinemap.cli)
    if n_jobs is None:  # this worker's share of its machine's CPUs
        from distributed import get_worker

        from .segment import default_jobs

        n_jobs = max(1, default_jobs() // max(1, get_worker().state.nthreads))
    model = _load_bytes(svm, load_model)
    trav = _load_bytes(fusion, load_traversability) if fusion is not None else None
    if isinstance(src, tuple) and src and isinstance(src[0], str):
        from .io.image import open_spec

        raster = _cached(("raster", src, _file_state(src)), lambda: open_spec(src))
        read = raster.read_window
    else:
        image, valid = src

        def read(r0, r1, c0, c1):
            return image, valid
    before = cv2.getNumThreads()
    cv2.setNumThreads(n_jobs)
    try:
        return run_block(read, model, trav, opts, block, step, n_jobs=n_jobs)
    finally:
        cv2.setNumThreads(before)
        _trim()


def _peak_rss() -> int:
    """This process's peak resident memory (bytes)."""
    import resource
    import sys

    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(r if sys.platform == "darwin" else r * 1024)


#: seconds a tcp:// --scheduler has to send its handshake (a dask scheduler sends it at once)
HANDSHAKE_TIMEOUT = 10.0


def _probe(address: str) -> None:
    """Fail fast, in one line, when nothing listens at a tcp:// scheduler address (dask itself retries for
    its whole timeout)."""
    import socket
    from urllib.parse import urlsplit

    shown = address if len(address) <= 80 else f"{address[:60]}...({len(address)} characters)"
    try:
        u = urlsplit(address if "://" in address else f"tcp://{address}")
    except ValueError:  # "tcp://[::1": an unclosed IPv6 bracket
        raise UsageError(f"--scheduler {shown}: not an address (expected tcp://HOST:PORT)") from None
    if u.scheme not in ("tcp", "tls"):
        raise UsageError(f"--scheduler {shown}: vinemap connects to tcp:// or tls:// scheduler addresses")
    try:
        host, port = u.hostname, u.port
    except ValueError:
        raise UsageError(f"--scheduler {shown}: not an address (expected tcp://HOST:PORT)") from None
    if not host or not port:
        raise UsageError(f"--scheduler {shown}: not an address (expected tcp://HOST:PORT)")
    try:
        sock = socket.create_connection((host, port), timeout=10)
    except OSError as exc:
        raise VinemapError(f"--scheduler {shown}: cannot reach the dask scheduler "
                           f"({exc.strerror or exc})") from None
    if u.scheme != "tcp":
        sock.close()
        return
    # a dask scheduler writes its handshake as soon as it accepts; a silent listener, an HTTP server or
    # another service writes nothing (dask would then wait for it for minutes)
    first = b""
    try:
        sock.settimeout(HANDSHAKE_TIMEOUT)
        while len(first) < 8:  # the handshake's first 8 bytes: the length of its frames
            chunk = sock.recv(16 - len(first))
            if not chunk:
                break
            first += chunk
    except OSError:
        pass
    finally:
        sock.close()
    if not first:
        raise VinemapError(f"--scheduler {shown}: something listens there but it is not a dask scheduler "
                           f"(no handshake within {HANDSHAKE_TIMEOUT:g} s)")
    if first.startswith(b"SSH-"):
        raise VinemapError(f"--scheduler {shown}: that is an SSH server, not a dask scheduler")
    import struct

    # a server that greets with text (SMTP, FTP, a database) would have its first 8 bytes read by dask as a
    # frame length: 'Unable to allocate 6.78 EiB'. A dask handshake is a few hundred bytes.
    if len(first) < 8 or not 0 < struct.unpack("<Q", first[:8])[0] < (1 << 24):
        raise VinemapError(f"--scheduler {shown}: something listens there but it is not a dask scheduler "
                           f"(it greets with {first[:24]!r})")


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while the local cluster's processes start, so they inherit that (an ignored signal stays
    ignored across exec): a Ctrl-C at the terminal, which reaches every process of the foreground group, then
    interrupts only this one, which shuts the cluster down, instead of printing a traceback from each worker."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None):
    """A dask.distributed client: on the scheduler at ``scheduler``, or on a local cluster of ``workers``
    processes (one task at a time each, loopback only); closed (and the local cluster shut down) after."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise UsageError("--workers/--scheduler need dask.distributed: pip install 'vinemap-robotics[dask]'") \
            from None
    cluster = None
    quiet = {}
    if not log.isEnabledFor(logging.DEBUG):  # dask's own tracebacks (a lost scheduler) only at -vv
        # dask's configuration gives its child loggers levels of their own (distributed.client logged
        # "ERROR - Failed to reconnect to scheduler" under -q): quiet every one of them, not only the parents
        roots = ("distributed", "tornado", "asyncio")
        names = set(roots) | {n for n in logging.root.manager.loggerDict if n.split(".")[0] in roots}
        for name in sorted(names):
            quiet[name] = logging.getLogger(name).level
            logging.getLogger(name).setLevel(logging.CRITICAL + 10)
    try:
        if scheduler is not None:
            _probe(scheduler)
            try:
                client = Client(scheduler, timeout="20s")
            except Exception as exc:  # dask raises a zoo of errors for addresses it cannot use
                raise VinemapError(f"--scheduler {scheduler}: cannot connect to the dask scheduler "
                                   f"({type(exc).__name__}: {exc})") from None
        else:
            import warnings

            with warnings.catch_warnings(), _sigint_ignored():
                warnings.simplefilter("ignore")
                cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None,
                                       silence_logs=logging.ERROR)
            client = Client(cluster)
        try:
            yield client
            try:
                peaks = client.run(_peak_rss)
                log.info("peak memory: client %.2f GB; workers %s", _peak_rss() / 1e9,
                         ", ".join(f"{v / 1e9:.2f} GB" for v in peaks.values()))
            except Exception:  # a report only
                pass
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
        for name, level in quiet.items():
            logging.getLogger(name).setLevel(level)


def local_jobs(workers: int) -> int:
    """Threads per task on a local cluster of ``workers`` processes: the CPUs shared out."""
    from .segment import default_jobs

    return max(1, default_jobs() // max(1, int(workers)))
