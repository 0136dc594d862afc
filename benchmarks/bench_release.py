"""The previous release and the current code side by side, in one run, with the ratio.

    python benchmarks/bench_release.py                          # release e531b89 (2026-12-14), best of 3
    python benchmarks/bench_release.py --repeats 5 --json results/bench_release.json
    python benchmarks/bench_release.py --release <commit> --venv /tmp/vinemap-release   # keep/reuse the venv

The release commit is taken from this repository (``git archive``) and installed
(``pip install --no-deps``, with setuptools from the package index) into a temporary virtual environment made with
``--system-site-packages``, so it reuses this machine's numpy, numba, OpenCV, ...
and needs no network.  The current code is the ``vinemap`` that ``--python``
(default: this interpreter) imports; the script checks that it is this checkout.

Each command is run once untimed per version first (each version compiles or
loads its own numba cache, which numba keeps beside that version's sources),
then the versions alternate, command by command, ``--repeats`` times; the table
gives the best wall time of each (and the median in the JSON).  This 2-core VM's
speed drifts from minute to minute, so only figures of one run compare.

Inputs (PNOA 2020 © IGN España / ITACyL, CC BY 4.0; found through
``VINEMAP_DATA``, default ``../shared/data/pnoa``): the 5 MP training tile
``train/pnoa_0345_6-4_0.png``, copied with a world file and ``.prj`` made from
its ``.geo.json``; a 1.6 MP crop of it (1265 x 1265 px from its upper-left
corner) and a 6.3 MP raster (2510 x 2510 px, the tile mirrored at its right
and bottom edges) for the marginal cost of ``vinemap segment`` (pictures
included): (t(6.3 MP) - t(1.6 MP)) / 4.7 MP, which leaves out start-up.

Rows: ``vinemap --help`` (start-up); ``vinemap build`` of the 5 MP tile with
default options; ``vinemap build --rows`` (the release has no row stage, so its
column is empty and the table gives its added cost over the current default
build); ``vinemap segment`` of the two rasters.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RELEASE = "e531b89"
TILE = "pnoa_0345_6-4_0"
SMALL, LARGE = 1265, 2510  # px on a side: 1.60 MP and 6.30 MP


def data_dir() -> Path:
    return Path(os.environ.get("VINEMAP_DATA", ROOT.parent / "shared" / "data" / "pnoa"))


def _mirror(n_out: int, n: int) -> np.ndarray:
    x = np.arange(n_out) % (2 * n)
    return np.where(x < n, x, 2 * n - 1 - x)


def _write_png(path: Path, image: np.ndarray, transform, crs: str | None) -> None:
    from PIL import Image

    Image.fromarray(image).save(path, compress_level=1)
    a, _, c, _, e, f = transform  # world file: the centre of the upper-left pixel
    path.with_suffix(".pgw").write_text(f"{a!r}\n0.0\n0.0\n{e!r}\n{c + a / 2!r}\n{f + e / 2!r}\n")
    if crs:
        path.with_suffix(".prj").write_text(crs + "\n")


def make_inputs(work: Path) -> dict:
    """The 5 MP tile, the 1.6 MP crop and the 6.3 MP mirrored raster, each a PNG with world file and .prj."""
    from PIL import Image

    src = data_dir() / "train" / f"{TILE}.png"
    if not src.is_file():
        raise SystemExit(f"{src}: the real tile is needed (set VINEMAP_DATA)")
    geo = json.loads(src.with_name(f"{TILE}.geo.json").read_text())
    t, crs = geo["transform"], geo.get("crs")
    img = np.asarray(Image.open(src).convert("RGB"))
    H, W = img.shape[:2]
    out = {}
    tile = work / f"{TILE}.png"
    shutil.copyfile(src, tile)
    a, _, c, _, e, f = t
    tile.with_suffix(".pgw").write_text(f"{a!r}\n0.0\n0.0\n{e!r}\n{c + a / 2!r}\n{f + e / 2!r}\n")
    if crs:
        tile.with_suffix(".prj").write_text(crs + "\n")
    out["tile"] = (tile, H * W / 1e6)
    small = work / "crop_1.6mp.png"
    _write_png(small, np.ascontiguousarray(img[:SMALL, :SMALL]), t, crs)
    out["small"] = (small, SMALL * SMALL / 1e6)
    large = work / "mirror_6.3mp.png"
    big = img[_mirror(LARGE, H)][:, _mirror(LARGE, W)]
    _write_png(large, np.ascontiguousarray(big), t, crs)
    out["large"] = (large, LARGE * LARGE / 1e6)
    return out


def release_python(commit: str, venv: Path) -> Path:
    """A venv (system site-packages) holding ``commit`` of this repository, installed without dependencies."""
    py = venv / "bin" / "python"
    stamp = venv / "vinemap-release-commit"
    full = subprocess.run(["git", "-C", str(ROOT), "rev-parse", commit], check=True, capture_output=True,
                          text=True).stdout.strip()
    if py.is_file() and stamp.is_file() and stamp.read_text().strip() == full:
        return py
    shutil.rmtree(venv, ignore_errors=True)
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
    src = venv / "src"
    src.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", "--format=tar", full], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
    # pip's isolated build fetches setuptools from the package index (or its local mirror); the release's own
    # dependencies come from the system site-packages
    subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", str(src)], check=True)
    stamp.write_text(full + "\n")
    return py


def where(py: Path | str) -> str:
    return subprocess.run([str(py), "-c", "import vinemap; print(vinemap.__file__)"], check=True,
                          capture_output=True, text=True, cwd=tempfile.gettempdir()).stdout.strip()


def _head() -> str:
    """This checkout's commit, with "+changes" when vinemap/ differs from it."""
    def git(*a):
        return subprocess.run(["git", "-C", str(ROOT), *a], capture_output=True, text=True).stdout.strip()

    return git("rev-parse", "--short", "HEAD") + ("+changes" if git("status", "--porcelain", "vinemap") else "")


def run(cmd: list[str], env: dict) -> float:
    t = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}):\n{p.stderr[-2000:]}")
    return wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--release", default=RELEASE, help="the commit to compare with (default: %(default)s)")
    ap.add_argument("--python", default=sys.executable, help="the interpreter of the current code")
    ap.add_argument("--repeats", "-n", type=int, default=3, help="timed runs of each command and version")
    ap.add_argument("--venv", type=Path, default=None,
                    help="where to install the release (kept and reused; default: a temporary folder)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vinemap-bench-release-"))
    try:
        venv = args.venv if args.venv is not None else tmp / "venv"
        versions = {"release": release_python(args.release, venv), "current": Path(args.python)}
        for name, py in versions.items():
            loc = where(py)
            print(f"{name}: {py} imports {loc}", flush=True)
            if name == "current" and not Path(loc).resolve().is_relative_to(ROOT):
                raise SystemExit(f"--python {py} imports vinemap from {loc}, not from this checkout {ROOT}")
            if name == "release" and not Path(loc).resolve().is_relative_to(venv.resolve()):
                raise SystemExit(f"the release venv imports vinemap from {loc}, not from {venv}")
        inputs = make_inputs(tmp)
        env = dict(os.environ)
        env.pop("PYTHONPATH", None)

        def cmds(name: str, py: Path) -> dict:
            vm = [str(py), "-m", "vinemap"]
            o = str(tmp / f"out_{name}")
            c = {"help": vm + ["--help"],
                 "build": vm + ["-q", "build", str(inputs["tile"][0]), "-o", o + "_build", "--overwrite"],
                 "segment_small": vm + ["-q", "segment", str(inputs["small"][0]), "-o", o + "_seg", "--overwrite"],
                 "segment_large": vm + ["-q", "segment", str(inputs["large"][0]), "-o", o + "_seg", "--overwrite"]}
            if name == "current":
                c["rows"] = vm + ["-q", "build", str(inputs["tile"][0]), "--rows", "-o", o + "_rows", "--overwrite"]
            return c

        plan = {name: cmds(name, py) for name, py in versions.items()}
        order = ["help", "build", "rows", "segment_small", "segment_large"]
        print("warm-up (untimed, one run of each command per version) ...", flush=True)
        for key in order:
            for name in versions:
                if key in plan[name]:
                    run(plan[name][key], env)
        times = {name: {k: [] for k in plan[name]} for name in versions}
        for i in range(args.repeats):
            for key in order:
                for name in (list(versions) if i % 2 == 0 else list(versions)[::-1]):
                    if key in plan[name]:
                        times[name][key].append(run(plan[name][key], env))
            print(f"  round {i + 1}/{args.repeats} done", flush=True)
        best = {n: {k: min(v) for k, v in t.items()} for n, t in times.items()}
        med = {n: {k: float(np.median(v)) for k, v in t.items()} for n, t in times.items()}
        dmp = inputs["large"][1] - inputs["small"][1]

        def marginal(b):
            return (b["segment_large"] - b["segment_small"]) / dmp

        rows = [("vinemap --help (s)", "help"), (f"build {inputs['tile'][1]:.2f} MP, default (s)", "build")]
        print()
        print(f"release {args.release} vs current ({_head()}), best of {args.repeats}, interleaved, "
              f"{os.cpu_count()} CPUs:")
        print(f"{'measure':<44} {'release':>9} {'current':>9} {'ratio':>7}")
        for label, key in rows:
            r, c = best["release"][key], best["current"][key]
            print(f"{label:<44} {r:9.3f} {c:9.3f} {c / r:7.2f}")
        c = best["current"]["rows"]
        print(f"{'build --rows (s)':<44} {'-':>9} {c:9.3f} {'':>7}")
        print(f"{'  --rows added cost over default build (s)':<44} {'-':>9} {c - best['current']['build']:9.3f}")
        for label, key, mp in ((f"segment {inputs['small'][1]:.2f} MP (s)", "segment_small", inputs["small"][1]),
                               (f"segment {inputs['large'][1]:.2f} MP (s)", "segment_large", inputs["large"][1])):
            r, c = best["release"][key], best["current"][key]
            print(f"{label:<44} {r:9.3f} {c:9.3f} {c / r:7.2f}")
        mr, mc = marginal(best["release"]), marginal(best["current"])
        print(f"{'segment marginal (s/MP, pictures included)':<44} {mr:9.3f} {mc:9.3f} {mc / mr:7.2f}")
        if args.json:
            doc = {"release": args.release, "repeats": args.repeats, "cpus": os.cpu_count(),
                   "machine": platform.processor() or platform.machine(), "current": _head(),
                   "inputs_mp": {k: v[1] for k, v in inputs.items()},
                   "best_s": best, "median_s": med, "all_s": times,
                   "segment_marginal_s_per_mp": {"release": mr, "current": mc},
                   "rows_added_s": best["current"]["rows"] - best["current"]["build"]}
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(doc, indent=1) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
