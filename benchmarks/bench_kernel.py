"""The SVM kernel alone, this checkout against an older commit, side by side in one run.

    python benchmarks/bench_kernel.py                     # against 939a868 (before the portable sums)
    python benchmarks/bench_kernel.py --ref e531b89 --classes 2 --rounds 3

Times :func:`vinemap.segment.decision_maps` (LBP bins excluded: only the RBF
kernel) with one thread on a 1024 x 1024 crop of the training tile
``pnoa_0345_6-4_0`` (``$VINEMAP_DATA/train``, default ``../shared/data/pnoa``)
with the shipped 2- and 4-class models.  The older commit is checked out into
a temporary git worktree and imported from there, in its own process with its
own numba cache; the two versions alternate, each best of ``--rounds``
(after one untimed call that compiles or loads the kernels).  Prints s/MP of
each and their ratio, and the largest difference between their decision
values.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = r"""
import json, sys, time
import numpy as np
from PIL import Image
from vinemap.descriptors import pixel_bins
from vinemap.io.model import default_model_path, load_model
from vinemap import segment
tile, n, rounds, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
img = np.ascontiguousarray(np.array(Image.open(tile).convert("RGB"))[:1024, :1024])
m = load_model(default_model_path(n))
bins = pixel_bins(img, m.descriptor, n_jobs=1)
d = segment.decision_maps(None, m, bins=bins, n_jobs=1)
ts = []
for _ in range(rounds):
    t = time.perf_counter()
    d = segment.decision_maps(None, m, bins=bins, n_jobs=1)
    ts.append(time.perf_counter() - t)
np.save(out, d)
print(json.dumps({"best": min(ts), "mp": img.shape[0] * img.shape[1] / 1e6}))
"""


def _run(src: Path, cache: Path, tile: Path, n: int, rounds: int, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), NUMBA_CACHE_DIR=str(cache))
    r = subprocess.run([sys.executable, "-c", CHILD, str(tile), str(n), str(rounds), str(out)], env=env,
                       capture_output=True, text=True, check=True, cwd=tempfile.gettempdir())
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ref", default="939a868", help="older commit to compare with (default: %(default)s)")
    ap.add_argument("--classes", type=int, nargs="+", default=[2, 4], choices=[2, 4])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--pairs", type=int, default=2, help="alternations of the two versions (best over all)")
    args = ap.parse_args()
    import numpy as np

    data = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))
    tile = data / "train" / "pnoa_0345_6-4_0.png"
    if not tile.exists():
        sys.exit(f"bench_kernel: {tile} not found (set VINEMAP_DATA)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "ref"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(old), args.ref], check=True,
                       capture_output=True)
        try:
            for n in args.classes:
                best = {"ref": float("inf"), "this": float("inf")}
                for _ in range(args.pairs):
                    for name, src in (("ref", old), ("this", ROOT)):
                        r = _run(src, tmp / f"cache-{name}", tile, n, args.rounds, tmp / f"{name}{n}.npy")
                        best[name] = min(best[name], r["best"] / r["mp"])
                a, b = np.load(tmp / f"ref{n}.npy"), np.load(tmp / f"this{n}.npy")
                print(f"{n}-class kernel, 1 thread: {args.ref} {best['ref']:.3f} s/MP, this checkout "
                      f"{best['this']:.3f} s/MP, ratio {best['this'] / best['ref']:.2f}; "
                      f"max |decision difference| {float(np.abs(a - b).max()):.2e}")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False,
                           capture_output=True)


if __name__ == "__main__":
    main()
