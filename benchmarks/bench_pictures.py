"""PNG encoding of a default build's pictures, in s/MP of the tile.

    python benchmarks/bench_pictures.py                 # the 5 MP training tile, best of 5
    python benchmarks/bench_pictures.py --json results/bench_pictures.json

Builds the default map of ``$VINEMAP_DATA/train/pnoa_0345_6-4_0.png`` (default
``../shared/data/pnoa``; PNOA 2020 © IGN España / ITACyL, CC BY 4.0) in memory
with :func:`vinemap.pipeline.build_map`, then times the encoding of all its
pictures together, as ``vinemap build`` encodes them
(:func:`vinemap.pipeline.encode_pngs`: palette and grey PNGs, the "up" filter,
zlib level 1, the overlay every 2nd pixel), on one thread and on every CPU.  In
the same run it times the previous way, for comparison: the same five
pictures as full-resolution RGB at zlib level 2 with libpng's adaptive filters
(what ``build`` wrote before; the heatmaps here in their 255 palette colours,
not the previous 1024 levels), also on one thread and on every CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
TILE = "pnoa_0345_6-4_0"


def best(fn, n):
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        out = fn()
        ts.append(time.perf_counter() - t)
    return min(ts), float(np.median(ts)), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tile", type=Path, default=None)
    ap.add_argument("--repeats", "-n", type=int, default=5)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    import cv2

    from vinemap.io.image import encode_png, read_tile
    from vinemap.io.model import load_model
    from vinemap.pipeline import MapOptions, build_map, encode_pngs
    from vinemap.render import picture_rgb
    from vinemap.segment import default_jobs
    from vinemap.traversability import load_traversability

    data = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
    path = args.tile or data / "train" / f"{TILE}.png"
    if not path.is_file():
        raise SystemExit(f"{path}: the real tile is needed (set VINEMAP_DATA)")
    tile = read_tile(path)
    mp = tile.height * tile.width / 1e6
    built = build_map(tile, load_model(), MapOptions(resolution=0.25), gsd=0.25, traversability=load_traversability())
    pics, pal = built.pictures, built.palettes
    ncpu = default_jobs()
    res = {"tile": str(path), "megapixels": mp, "cpus": ncpu, "repeats": args.repeats, "pictures": {}}
    print(f"{path.name}: {tile.width} x {tile.height} px ({mp:.2f} MP), {ncpu} CPUs, best of {args.repeats}")
    total = 0
    for k, v in pics.items():
        t, _, b = best(lambda v=v, k=k: encode_png(v, palette=pal.get(k)), args.repeats)
        kind = "palette" if k in pal else ("grey" if v.ndim == 2 else "RGB")
        res["pictures"][k] = {"shape": list(v.shape[:2]), "kind": kind, "step": built.steps[k], "seconds": t,
                              "bytes": len(b)}
        total += len(b)
        print(f"  {k:<10} {v.shape[1]:>5} x {v.shape[0]:<5} {kind:<7} every {built.steps[k]} px  {t:.3f} s"
              f"  {len(b) / 1e6:.2f} MB")
    t1, m1, _ = best(lambda: encode_pngs(pics, n_jobs=1, palettes=pal), args.repeats)
    tn, mn, _ = best(lambda: encode_pngs(pics, n_jobs=ncpu, palettes=pal), args.repeats)
    # the previous pictures: five full-resolution RGB arrays, zlib level 2, libpng's adaptive filters
    from vinemap.render import overlay

    old = {k: picture_rgb(v, pal.get(k)) for k, v in pics.items()}
    old["overlay"] = overlay(built_image(tile), old["classes"])  # at full resolution
    old_params = [cv2.IMWRITE_PNG_COMPRESSION, 2]

    def enc_old(v):
        ok, buf = cv2.imencode(".png", np.ascontiguousarray(v[..., ::-1]), old_params)
        return buf

    def old_all(n):
        with ThreadPoolExecutor(n) as ex:
            return [f.result() for f in [ex.submit(enc_old, v) for v in old.values()]]

    o1, om1, ob = best(lambda: old_all(1), args.repeats)
    on, omn, _ = best(lambda: old_all(ncpu), args.repeats)
    res.update(total_bytes=total, one_thread_s=t1, one_thread_median_s=m1, threads_s=tn, threads_median_s=mn,
               previous={"one_thread_s": o1, "threads_s": on, "total_bytes": int(sum(len(b) for b in ob))})
    print(f"all pictures, 1 thread:   {t1:.3f} s = {t1 / mp:.4f} s/MP  (previous: {o1:.3f} s = {o1 / mp:.4f} s/MP)")
    print(f"all pictures, {ncpu} threads:  {tn:.3f} s = {tn / mp:.4f} s/MP  "
          f"(previous: {on:.3f} s = {on / mp:.4f} s/MP)")
    print(f"bytes: {total / 1e6:.2f} MB  (previous: {res['previous']['total_bytes'] / 1e6:.2f} MB)")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


def built_image(tile):
    """The normalised tile the pictures show (as build_map reads it)."""
    from vinemap.io.model import load_model
    from vinemap.photometric import normalised_source

    return normalised_source(tile, load_model()).image


if __name__ == "__main__":
    sys.exit(main())
