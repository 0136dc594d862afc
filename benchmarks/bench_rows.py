"""Benchmark of the row stage (``vinemap build --rows``): seconds per megapixel on real tiles.

    python benchmarks/bench_rows.py --json results/bench_rows.json

Per real tile (the three vineyard tiles of ``$VINEMAP_DATA/train``, or the
shipped sample when they are absent), the shipped 2-class model segments the
tile once; then the row stage (``vinemap.rows.detect_rows``) runs on the map,
best of 3, and its cost is given per megapixel of the *tile*.

The hot step is the band-pass of each spectrum peak.  vinemap demodulates it:
it inverse-transforms only the few frequency bins round the peak (a small
grid) and interpolates that low-pass signal back, times the carrier, at the
pixels it needs.  The plain reference multiplies the whole spectrum by the
same filter and inverse-transforms at full size.  Both run here on the
largest vineyard component of each tile, with their agreement (phase
difference where the response is strong).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DATA = Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))


def best_of(fn, n=3):
    times, out = [], None
    for _ in range(n):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times)), out


def plain_bandpass(F, k, opts):
    """Reference: the same one-sided Gaussian over the whole spectrum, full-size inverse FFT."""
    from scipy import fft as sfft

    h, w = F.shape
    fr = sfft.fftfreq(h)[:, None]
    fc = sfft.fftfreq(w)[None, :]
    f0 = float(np.hypot(*k))
    f = np.hypot(fr, fc)
    dth = np.angle(np.exp(1j * (np.arctan2(fr, fc) - math.atan2(k[0], k[1]))))
    G = np.exp(-0.5 * ((f - f0) / (opts.radial_sigma * f0)) ** 2 - 0.5 * (dth / math.radians(opts.angular_sigma_deg)) ** 2)
    return sfft.ifft2(F * G.astype(np.float32), workers=2)


def main() -> int:
    import cv2
    from scipy import fft as sfft

    from vinemap.descriptors import rgb_to_gray
    from vinemap.io.image import read_tile
    from vinemap.io.model import load_model
    from vinemap.occupancy import occupancy_from_probability, remove_specks
    from vinemap.pipeline import segment_tile
    from vinemap.rows import RowOptions, _Band, _find_peaks, _low_grid, detect_rows

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    tiles = [p.with_name(p.name[: -len(".rows.json")] + ".png") for p in sorted((DATA / "train").glob("*.rows.json"))]
    if not tiles:
        tiles = [ROOT / "vinemap" / "data" / "sample_tile.png"]
        print(f"no real tiles in {DATA / 'train'}: the shipped sample only", file=sys.stderr)
    model = load_model()
    opts = RowOptions()
    rows_out = []
    print(f"{'tile':<18}{'MP':>6}{'rows s':>9}{'s/MP':>8}{'median':>8}{'parcels':>9}{'rows':>7}"
          f"{'  band-pass on the largest component: plain s / fast s / ratio / phase diff (median, p99) rad'}")
    for path in tiles:
        t = read_tile(path)
        H, W = t.image.shape[:2]
        mp = H * W / 1e6
        seg = segment_tile(t, model)
        grid = remove_specks(occupancy_from_probability(seg.vineyard, valid=seg.valid), 16)
        vine = grid == 100
        best, med, res = best_of(lambda: detect_rows(t.image, vine, grid, resolution=0.25, options=opts), 3)
        # the band-pass step on the largest component, both ways
        n, lab, stats, _ = cv2.connectedComponentsWithStats(vine.astype(np.uint8), connectivity=8)
        big = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
        x0, y0, bw, bh = stats[big, :4]
        mask = lab[y0:y0 + bh, x0:x0 + bw] == big
        g = rgb_to_gray(t.image)[y0:y0 + bh, x0:x0 + bw].astype(np.float32)
        x = (g - g[mask].mean()) * mask
        F = sfft.fft2(x, workers=2)
        power = F.real ** 2 + F.imag ** 2
        peaks = _find_peaks(power, sfft.fftfreq(bh), sfft.fftfreq(bw), 0.25 / opts.max_spacing,
                            0.25 / opts.min_spacing, opts)
        k = peaks[0].k
        rr, cc = np.nonzero(mask)
        t_plain, _, ref = best_of(lambda: plain_bandpass(F, k, opts)[rr, cc], 3)
        m = _low_grid(bh, bw, peaks[:1], opts)
        t_fast, _, fast = best_of(lambda: _Band(F, k, m, opts, 2).response_at(rr, cc), 3)
        strong = np.abs(ref) >= 0.2 * np.percentile(np.abs(ref), 80)
        dphi = np.abs(np.angle(fast[strong] * np.conj(ref[strong])))
        entry = {"tile": path.stem, "megapixels": round(mp, 3), "rows_s_best": round(best, 3),
                 "rows_s_median": round(med, 3), "s_per_mp": round(best / mp, 3), "s_per_mp_median": round(med / mp, 3),
                 "parcels": len(res.parcels), "rows": len(res.rows), "corridors": len(res.corridors),
                 "bandpass": {"component_px": int(mask.sum()), "plain_s": round(t_plain, 4), "fast_s": round(t_fast, 4),
                              "ratio": round(t_plain / t_fast, 1), "phase_diff_median_rad": float(np.median(dphi)),
                              "phase_diff_p99_rad": float(np.percentile(dphi, 99))}}
        rows_out.append(entry)
        b = entry["bandpass"]
        print(f"{path.stem:<18}{mp:>6.2f}{best:>9.3f}{best / mp:>8.3f}{med / mp:>8.3f}{len(res.parcels):>9}"
              f"{len(res.rows):>7}   {b['plain_s']:.3f} / {b['fast_s']:.3f} / {b['ratio']:.1f}x / "
              f"{b['phase_diff_median_rad']:.2g}, {b['phase_diff_p99_rad']:.2g}", flush=True)
    total_mp = sum(e["megapixels"] for e in rows_out)
    total_s = sum(e["rows_s_best"] for e in rows_out)
    print(f"all tiles: {total_mp:.2f} MP, row stage {total_s:.2f} s, {total_s / total_mp:.3f} s/MP (best of 3 each)")
    if a.json:
        a.json.parent.mkdir(parents=True, exist_ok=True)
        a.json.write_text(json.dumps({"tiles": rows_out, "s_per_mp_all": round(total_s / total_mp, 3),
                                      "cpus": os.cpu_count()}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
