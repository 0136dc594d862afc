"""A 20,000 x 20,000 px (400 MP) mosaic: one process against a local dask cluster, and cost per megapixel
against a single 5 MP tile.

    python benchmarks/bench_mosaic.py --json results/bench_mosaic.json [--size 20000] [--workers 2]

The mosaic is made from the real PNOA tile ``pnoa_0345_6-4_0`` (2293 x 2197 px, 0.25 m; PNOA 2020 © IGN
España / ITACyL, CC BY 4.0; found through ``VINEMAP_DATA``, default ``../shared/data/pnoa``): the tile is
repeated by mirroring (pixel ``(r, c)`` of the mosaic is pixel ``(m(r, H), m(c, W))`` of the tile, where
``m(x, n)`` reflects ``x`` back and forth over ``0..n-1``), so the image is continuous across the
repeats and has no seam a descriptor could see.  It is written once (then reused) as a folder of 4 x 4
GeoTIFF sheets of 5000 x 5000 px (EPSG:25830, tiled 512 px, DEFLATE), the way an estate arrives, and
built with the command line exactly as a user would:

1. ``vinemap build TILE.tif`` on the 5 MP tile alone, 3 times (best and median wall time);
2. ``vinemap build SHEETS/`` in one process (blocks of 3072 px, one after the other);
3. ``vinemap build SHEETS/ --workers N`` on a local cluster of N worker processes;

each as a fresh process, with its wall time, MP/s and peak resident memory: the command's own (from
``wait4``) and, for 3, every worker's (the build reports them at ``-v``).  The bytes of every map file of
2 and 3 must be equal.  Cost per megapixel = wall time / megapixels, startup included for both.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from vinemap.blocks import BLOCK_SIZE  # noqa: E402
TILE = "pnoa_0345_6-4_0"
SHEET = 5000


def data_dir() -> Path:
    return Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))


def _mirror(n_out: int, n: int) -> np.ndarray:
    x = np.arange(n_out) % (2 * n)
    return np.where(x < n, x, 2 * n - 1 - x)


def make_mosaic(out: Path, size: int) -> Path:
    """The folder of GeoTIFF sheets (written once; a manifest says what it holds)."""
    import rasterio
    from affine import Affine

    manifest = {"tile": TILE, "size": size, "sheet": SHEET, "how": "mirrored repeats", "version": 1}
    folder = out / f"mosaic_{size}"
    mf = folder / "manifest.json"
    if mf.is_file() and json.loads(mf.read_text()) == manifest:
        return folder
    shutil.rmtree(folder, ignore_errors=True)
    folder.mkdir(parents=True)
    src = data_dir() / "train" / f"{TILE}.tif"
    with rasterio.open(src) as ds:
        img = ds.read()
        t = ds.transform
        crs = ds.crs
    _, H, W = img.shape
    rows, cols = _mirror(size, H), _mirror(size, W)
    for r0 in range(0, size, SHEET):
        for c0 in range(0, size, SHEET):
            part = img[:, rows[r0:r0 + SHEET]][:, :, cols[c0:c0 + SHEET]]
            h, w = part.shape[1:]
            with rasterio.open(folder / f"sheet_r{r0 // SHEET}c{c0 // SHEET}.tif", "w", driver="GTiff", width=w,
                               height=h, count=3, dtype="uint8", crs=crs,
                               transform=Affine(t.a, 0, t.c + c0 * t.a, 0, t.e, t.f + r0 * t.e), tiled=True,
                               blockxsize=512, blockysize=512, compress="deflate", predictor=2) as dst:
                dst.write(part)
    mf.write_text(json.dumps(manifest))
    return folder


def run_measured(cmd: list[str]) -> dict:
    """``run`` with the child's own peak RSS from wait4."""
    t = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    err = p.stderr.read()
    _, status, ru = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t
    code = os.waitstatus_to_exitcode(status)
    if code != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({code}):\n{err[-2000:]}")
    return {"wall_s": round(wall, 2), "peak_rss_gb": round(ru.ru_maxrss * 1024 / 1e9, 3), "stderr": err}


def workers_peaks(stderr: str) -> list[float]:
    m = re.search(r"peak memory: client [\d.]+ GB; workers (.*)", stderr)
    return [float(v) for v in re.findall(r"([\d.]+) GB", m.group(1))] if m else []


def same_bytes(a: Path, b: Path) -> bool:
    fa = sorted(p.name for p in a.iterdir())
    fb = sorted(p.name for p in b.iterdir())
    return fa == fb and all((a / n).read_bytes() == (b / n).read_bytes() for n in fa)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=20000)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--work", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "vinemap-bench-mosaic")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    tile = data_dir() / "train" / f"{TILE}.tif"
    if not tile.is_file():
        raise SystemExit(f"{tile}: the real tile is needed (set VINEMAP_DATA)")
    vm = [sys.executable, "-m", "vinemap"]
    t = time.perf_counter()
    folder = make_mosaic(args.work, args.size)
    print(f"mosaic: {folder} ({args.size} x {args.size} px in {len(list(folder.glob('*.tif')))} sheets; "
          f"{time.perf_counter() - t:.0f} s to make or check)", flush=True)
    mp_tile = 2293 * 2197 / 1e6
    mp = args.size * args.size / 1e6
    out = args.work / "out"
    shutil.rmtree(out, ignore_errors=True)
    single = []
    for i in range(4):  # a warm-up (numba's cache, the page cache), then 3 timed
        d = out / f"tile{i}"
        d.mkdir(parents=True)
        r = run_measured(vm + ["build", str(tile), "-o", str(d), "-q"])
        if i:
            single.append(r)
    walls = sorted(r["wall_s"] for r in single)
    tile_res = {"megapixels": round(mp_tile, 3), "wall_s_best": walls[0], "wall_s_median": walls[1],
                "s_per_mp_best": round(walls[0] / mp_tile, 4), "s_per_mp_median": round(walls[1] / mp_tile, 4),
                "peak_rss_gb": max(r["peak_rss_gb"] for r in single)}
    print(f"single 5 MP tile: {tile_res}", flush=True)
    res = {}
    for label, extra in (("one_process", []), (f"workers_{args.workers}", ["--workers", str(args.workers)])):
        d = out / label
        d.mkdir(parents=True)
        r = run_measured(vm + ["-v", "build", str(folder), "-o", str(d), "--name", "mosaic"] + extra)
        res[label] = {"wall_s": r["wall_s"], "mp_per_s": round(mp / r["wall_s"], 3),
                      "s_per_mp": round(r["wall_s"] / mp, 4), "peak_rss_gb_command": r["peak_rss_gb"]}
        peaks = workers_peaks(r["stderr"])
        if peaks:
            res[label]["peak_rss_gb_workers"] = peaks
        res[label]["cost_per_mp_vs_tile_best"] = round(res[label]["s_per_mp"] / tile_res["s_per_mp_best"], 3)
        res[label]["cost_per_mp_vs_tile_median"] = round(res[label]["s_per_mp"] / tile_res["s_per_mp_median"], 3)
        print(f"{label}: {res[label]}", flush=True)
    identical = same_bytes(out / "one_process", out / f"workers_{args.workers}")
    print(f"map files of the one-process and dask runs byte-identical: {identical}")
    result = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                          "platform": platform.platform()},
              "mosaic": {"size_px": args.size, "megapixels": mp, "sheets": len(list(folder.glob("*.tif"))),
                         "made_from": f"{TILE} mirrored", "block_size": BLOCK_SIZE},
              "tile": tile_res, "runs": res, "dask_bytes_identical": identical}
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
