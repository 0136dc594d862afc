"""Dense inference benchmark: plain reference vs the fast path, in one run.

    python benchmarks/bench_dense.py                       # shipped 2-class model, table + JSON
    python benchmarks/bench_dense.py --json results/bench.json --sizes 1 4 16

1. On the same real crop (by default the whole 800x800 shipped sample tile,
   PNOA 2020 © IGN España / ITACyL), the plain implementation -- scikit-image LBP, one explicit
   histogram per pixel, scikit-learn ``rbf_kernel`` with the support vectors --
   and the fast path (:func:`vinemap.segment.decision_maps`) are both run;
   printed: max |dp|, label agreement, s/MP of each (the fast path best of 5),
   their ratio.
2. The fast path alone on 1, 4 and 16 MP rasters made by mirroring the real
   sample tile, each in a fresh process, with its peak memory (max RSS); best
   and median of 3 runs (this VM's speed varies from minute to minute).
3. The wall time of the command ``vinemap build`` on a 5 MP tile.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _rss_mb() -> float:
    """Peak resident memory of this process (VmHWM; unlike ru_maxrss it starts afresh at exec)."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def mosaic(image: np.ndarray, megapixels: float) -> np.ndarray:
    """A real-imagery raster of about ``megapixels`` MP: the tile mirrored side by side."""
    side = int(round(np.sqrt(megapixels * 1e6)))
    reps = int(np.ceil(side / min(image.shape[:2]))) + 1
    big = np.pad(image, ((0, image.shape[0] * reps), (0, image.shape[1] * reps), (0, 0)), mode="symmetric")
    return np.ascontiguousarray(big[:side, :side])


def compare(model_path, crop_size: int) -> dict:
    from vinemap.io.image import read_tile
    from vinemap.io.model import load_model
    from vinemap.segment import decision_maps, decision_maps_reference, probabilities_from_decisions

    model = load_model(model_path)
    image = read_tile(ROOT / "vinemap" / "data" / "sample_tile.png").image
    r0 = (image.shape[0] - crop_size) // 2
    c0 = (image.shape[1] - crop_size) // 2
    crop = np.ascontiguousarray(image[r0:r0 + crop_size, c0:c0 + crop_size])
    mp = crop.shape[0] * crop.shape[1] / 1e6
    decision_maps(crop[:80, :80], model)  # JIT warm-up (cached on disk after the first run)
    t = time.perf_counter()
    ref = probabilities_from_decisions(decision_maps_reference(crop, model), model)
    t_ref = time.perf_counter() - t
    times = []
    for _ in range(5):
        t = time.perf_counter()
        fast = probabilities_from_decisions(decision_maps(crop, model), model)
        times.append(time.perf_counter() - t)
    t_fast = min(times)
    margin = np.abs(ref.max(0) - np.sort(ref, 0)[-2]) > 1e-3
    return {
        "crop_px": list(crop.shape[:2]),
        "n_support_vectors": int(model.svm.support_vectors.shape[0]),
        "windows": list(model.windows),
        "max_abs_dp": float(np.abs(ref - fast).max()),
        "label_agreement": float((ref.argmax(0) == fast.argmax(0)).mean()),
        "label_agreement_outside_tiny_margin": float((ref.argmax(0) == fast.argmax(0))[margin].mean()),
        "plain_s_per_mp": t_ref / mp,
        "fast_s_per_mp": t_fast / mp,
        "ratio": t_ref / t_fast,
    }


def one_size(model_path, megapixels: float, repeats: int = 3) -> dict:
    """Run in a fresh process: LBP + fast path + probabilities on a mosaic."""
    from vinemap.io.image import read_tile
    from vinemap.io.model import load_model
    from vinemap.segment import segment_image

    model = load_model(model_path)
    image = mosaic(read_tile(ROOT / "vinemap" / "data" / "sample_tile.png").image, megapixels)
    segment_image(image[:96, :96], model)  # warm-up
    base = _rss_mb()
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        seg = segment_image(image, model)
        times.append(time.perf_counter() - t)
        assert np.isfinite(seg.probabilities).all()
        del seg
    mp = image.shape[0] * image.shape[1] / 1e6
    return {"megapixels": mp, "seconds": min(times), "s_per_mp": min(times) / mp,
            "s_per_mp_median": float(np.median(times)) / mp, "repeats": repeats,
            "peak_rss_mb": _rss_mb(), "rss_before_mb": base}


def build_5mp(tmp: Path) -> dict:
    """Wall time of the command `vinemap build` on a 5 MP PNG tile (with world file), start-up included."""
    from PIL import Image

    from vinemap.io.image import read_tile

    image = mosaic(read_tile(ROOT / "vinemap" / "data" / "sample_tile.png").image, 5.0)
    tile = tmp / "tile5mp.png"
    Image.fromarray(image).save(tile, compress_level=1)
    (tmp / "tile5mp.pgw").write_text("0.25\n0\n0\n-0.25\n419745.625\n4624015.625\n")
    cmd = ["vinemap", "-q", "build", str(tile), "-o", str(tmp / "out"), "--overwrite"]
    subprocess.run(cmd, check=True, capture_output=True)  # first run may compile/cache numba kernels
    walls = []
    for _ in range(3):
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        walls.append(time.perf_counter() - t)
    return {"megapixels": image.shape[0] * image.shape[1] / 1e6, "wall_s": min(walls),
            "wall_s_median": float(np.median(walls))}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", default=None, help="model file (default: shipped 2-class)")
    ap.add_argument("--crop", type=int, default=800,
                    help="side of the crop for the plain-vs-fast comparison (800: the whole sample tile)")
    ap.add_argument("--sizes", type=float, nargs="+", default=[1, 4, 16], help="megapixels for the fast path")
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--_one", type=float, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a._one is not None:
        print(json.dumps(one_size(a.model, a._one)))
        return 0
    res = {"machine": {"python": platform.python_version(), "cpus": os.cpu_count(), "processor": platform.machine()}}
    res["compare"] = compare(a.model, a.crop)
    c = res["compare"]
    print(f"plain vs fast on a real {c['crop_px'][0]}x{c['crop_px'][1]} crop "
          f"({c['n_support_vectors']} support vectors, windows {c['windows']}):")
    print(f"  max |dp| = {c['max_abs_dp']:.2e}   label agreement = {c['label_agreement']:.6f} "
          f"({c['label_agreement_outside_tiny_margin']:.6f} outside a 1e-3 margin)")
    print(f"  plain {c['plain_s_per_mp']:.2f} s/MP   fast {c['fast_s_per_mp']:.3f} s/MP   ratio {c['ratio']:.0f}x")
    res["sizes"] = []
    print(f"{'MP':>6} {'seconds':>9} {'s/MP':>7} {'median s/MP':>12} {'peak RSS MB':>12}")
    for mp in a.sizes:
        cmd = [sys.executable, __file__, "--_one", str(mp)] + (["--model", a.model] if a.model else [])
        out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        res["sizes"].append(r)
        print(f"{r['megapixels']:6.1f} {r['seconds']:9.2f} {r['s_per_mp']:7.3f} {r['s_per_mp_median']:12.3f} "
              f"{r['peak_rss_mb']:12.0f}")
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        res["build_5mp"] = build_5mp(Path(tmp))
    b = res["build_5mp"]
    print(f"vinemap build on a {b['megapixels']:.1f} MP PNG tile: {b['wall_s']:.2f} s wall (best of 3, "
          f"median {b['wall_s_median']:.2f} s), start-up included")
    print(json.dumps(res))
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
