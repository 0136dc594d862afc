"""All-or-nothing output writing: old files or new ones, never a mix; the YAML last."""

import os

import pytest

from vinemap.errors import OutputExistsError, VinemapError
from vinemap.io import atomic
from vinemap.io.atomic import write_files_atomically


def test_writes_in_order_and_leaves_no_temporaries(tmp_path):
    files = [(tmp_path / "a.pgm", b"pgm"), (tmp_path / "a.yaml", b"yaml")]
    order = []
    real_replace = os.replace

    def spy(src, dst):
        order.append(os.path.basename(dst))
        real_replace(src, dst)

    atomic.os.replace = spy
    try:
        write_files_atomically(files)
    finally:
        atomic.os.replace = real_replace
    assert order == ["a.pgm", "a.yaml"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pgm", "a.yaml"]


@pytest.mark.parametrize("exc, raised, message", [
    (KeyboardInterrupt(), KeyboardInterrupt, None),
    (OSError(28, "No space left on device"), VinemapError, r"a\.yaml: cannot write \(No space left on device\)"),
])
def test_interrupt_while_writing_keeps_old_files(tmp_path, monkeypatch, exc, raised, message):
    (tmp_path / "a.pgm").write_bytes(b"old pgm")
    (tmp_path / "a.yaml").write_bytes(b"old yaml")
    calls = {"n": 0}
    real_fsync = os.fsync

    def failing_fsync(fd):
        calls["n"] += 1
        if calls["n"] == 2:  # while the second temporary is written
            raise exc
        real_fsync(fd)

    monkeypatch.setattr(atomic.os, "fsync", failing_fsync)
    with pytest.raises(raised, match=message):  # an error names the target, not the temporary
        write_files_atomically([(tmp_path / "a.pgm", b"new pgm"), (tmp_path / "a.yaml", b"new yaml")],
                               overwrite=True)
    assert (tmp_path / "a.pgm").read_bytes() == b"old pgm"
    assert (tmp_path / "a.yaml").read_bytes() == b"old yaml"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pgm", "a.yaml"]  # temporaries removed


def test_refuses_existing_without_overwrite_before_writing(tmp_path):
    (tmp_path / "a.yaml").write_bytes(b"old")
    with pytest.raises(OutputExistsError, match="a.yaml: output exists; pass --overwrite"):
        write_files_atomically([(tmp_path / "a.pgm", b"x"), (tmp_path / "a.yaml", b"y")])
    assert not (tmp_path / "a.pgm").exists()


def test_build_twice_is_byte_identical(tmp_path):
    from click.testing import CliRunner

    from conftest import SAMPLE
    from vinemap.cli import main

    outs = []
    for _ in range(2):
        r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--overwrite"])
        assert r.exit_code == 0, r.output
        outs.append({p.name: p.read_bytes() for p in tmp_path.iterdir()})
    from conftest import map_folder_names

    assert outs[0] == outs[1] and sorted(outs[0]) == map_folder_names(tmp_path / "sample_tile.yaml")


def test_sigterm_while_writing_removes_the_temporaries(tmp_path):
    """A SIGTERM while the temporaries are written: the process ends by SIGTERM, old files kept, no temporaries."""
    import signal
    import subprocess
    import sys

    (tmp_path / "a.pgm").write_bytes(b"old pgm")
    (tmp_path / "a.yaml").write_bytes(b"old yaml")
    code = f"""
import os, signal
from vinemap.io import atomic
real = os.fsync
n = [0]
def fsync(fd):
    n[0] += 1
    if n[0] == 2:
        os.kill(os.getpid(), signal.SIGTERM)
    real(fd)
atomic.os.fsync = fsync
atomic.write_files_atomically([({str(tmp_path / "a.pgm")!r}, b"new pgm"), ({str(tmp_path / "a.yaml")!r}, b"new")],
                              overwrite=True)
print("not reached")
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == -signal.SIGTERM, r.stderr
    assert "not reached" not in r.stdout
    assert (tmp_path / "a.pgm").read_bytes() == b"old pgm"
    assert (tmp_path / "a.yaml").read_bytes() == b"old yaml"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.pgm", "a.yaml"]


def test_stale_temporaries_of_a_killed_run_are_removed(tmp_path):
    stale = tmp_path / ".a.yaml.k1ll3d.tmp"
    stale.write_bytes(b"half")
    other = tmp_path / ".b.yaml.x.tmp"  # another map's: not this write's business
    other.write_bytes(b"x")
    write_files_atomically([(tmp_path / "a.pgm", b"p"), (tmp_path / "a.yaml", b"y")])
    assert not stale.exists() and other.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == [".b.yaml.x.tmp", "a.pgm", "a.yaml"]


def test_a_second_writer_waits_for_the_lock_then_gives_up(tmp_path):
    """Another thread (or process) holding the folder's lock makes a writer wait, then give up; the thread that
    holds it takes it again freely (a sheet build holds it for all its sheets)."""
    import threading

    from vinemap.io.atomic import LOCK_NAME, folder_lock

    held, release = threading.Event(), threading.Event()

    def holder():
        with folder_lock(tmp_path):
            held.set()
            release.wait(10)

    t = threading.Thread(target=holder)
    t.start()
    try:
        assert held.wait(10)
        assert (tmp_path / LOCK_NAME).exists()
        with pytest.raises(VinemapError, match="another vinemap process has been writing into this folder"):
            write_files_atomically([(tmp_path / "a.yaml", b"y")], lock_timeout=0.2)
        assert not (tmp_path / "a.yaml").exists()
    finally:
        release.set()
        t.join()
    assert not (tmp_path / LOCK_NAME).exists()  # released and removed
    with folder_lock(tmp_path):  # re-entrant within a thread
        write_files_atomically([(tmp_path / "b.yaml", b"y")], lock_timeout=0.2)
        assert (tmp_path / LOCK_NAME).exists()  # the outer hold still has it
    assert not (tmp_path / LOCK_NAME).exists()
    write_files_atomically([(tmp_path / "a.yaml", b"y")], lock_timeout=0.2)
    assert (tmp_path / "a.yaml").read_bytes() == b"y"


def test_two_writers_do_not_interleave(tmp_path):
    """Threads writing two versions of one map: the folder always ends with one whole version."""
    import threading

    errors = []

    def write(tag):
        try:
            for _ in range(20):
                write_files_atomically([(tmp_path / "m.pgm", tag * 1000), (tmp_path / "m_x.png", tag),
                                        (tmp_path / "m.yaml", tag)], overwrite=True)
        except Exception as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(t,)) for t in (b"A", b"B")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    tag = (tmp_path / "m.yaml").read_bytes()
    assert (tmp_path / "m.pgm").read_bytes() == tag * 1000 and (tmp_path / "m_x.png").read_bytes() == tag
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.pgm", "m.yaml", "m_x.png"]


def test_failed_build_leaves_no_empty_folder(tmp_path):
    import numpy as np
    from click.testing import CliRunner
    from PIL import Image

    from vinemap.cli import main

    p = tmp_path / "clear.png"
    Image.fromarray(np.zeros((64, 64, 4), np.uint8)).save(p)  # every pixel transparent: no data
    out = tmp_path / "new" / "maps"
    r = CliRunner().invoke(main, ["build", str(p), "-o", str(out)])
    assert r.exit_code == 1 and "no valid pixels" in r.output
    assert not (tmp_path / "new").exists()


def test_ctrl_c_during_the_renames_waits_for_them(tmp_path):
    """SIGINT delivered while the renames run (worker threads alive, as in a build) is raised after the last one."""
    import subprocess
    import sys

    for i in range(4):
        (tmp_path / f"f{i}").write_bytes(b"old")
    code = f"""
import os, signal, threading, time
import cv2, numpy as np
cv2.setNumThreads(4)
cv2.GaussianBlur(np.zeros((2000, 2000), np.float32), (0, 0), 5)  # OpenCV's worker threads now exist
from vinemap.io import atomic
real = os.replace
n = [0]
def replace(a, b):
    n[0] += 1
    if n[0] == 1:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.2)
    real(a, b)
atomic.os.replace = replace
try:
    atomic.write_files_atomically([(os.path.join({str(tmp_path)!r}, f"f{{i}}"), b"new") for i in range(4)],
                                  overwrite=True)
except KeyboardInterrupt:
    print("interrupted after", n[0])
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "interrupted after 4" in r.stdout, r.stdout + r.stderr
    assert all((tmp_path / f"f{i}").read_bytes() == b"new" for i in range(4))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f0", "f1", "f2", "f3"]


def test_same_folder_spelled_twice_is_locked_once(tmp_path):
    (tmp_path / "maps").mkdir()
    other = tmp_path / "maps" / ".." / "maps"
    write_files_atomically([(tmp_path / "maps" / "a.pgm", b"p"), (other / "a.yaml", b"y")], lock_timeout=0.5)
    assert (tmp_path / "maps" / "a.yaml").read_bytes() == b"y"


def test_stale_cleanup_escapes_glob_characters(tmp_path):
    keep = tmp_path / ".a.yaml.x.tmp"  # matched by the unescaped pattern ".[ab].yaml.*.tmp"
    keep.write_bytes(b"another map's")
    write_files_atomically([(tmp_path / "[ab].yaml", b"y")])
    assert keep.exists()


# ------------------------------------------------------------------ map sets: the YAML is the commit point
def _set(tag):
    """A map's files besides the YAML, each holding ``tag`` (the old map or the new one)."""
    return [(".pgm", b"P5 " + tag * 50), ("_vineyard.png", b"png " + tag), ("_rows.geojson", b"{} " + tag)]


def _yaml(names):
    lines = [f"image: {names['.pgm']}"]
    lines += ["files:"] + [f"  {s.strip('_').split('.')[0]}: {n}" for s, n in names.items() if s != ".pgm"]
    return ("\n".join(lines) + "\n").encode()


def _which_map(folder):
    """'old' or 'new': the map whose YAML the folder holds, after checking every file it names is whole and
    of the same generation; the names of files the YAML does not name."""
    import yaml

    doc = yaml.safe_load((folder / "m.yaml").read_text())
    named = [doc["image"], *doc["files"].values()]
    kinds = set()
    for n in named:
        data = (folder / n).read_bytes()
        kinds.add(data.split(b" ", 1)[1][:3])
    assert len(kinds) == 1, f"the YAML names files of two maps: {named}"
    others = sorted(p.name for p in folder.iterdir() if p.name not in named + ["m.yaml"])
    return {b"old": "old", b"new": "new"}[kinds.pop()], others


def _steps(folder):
    """The os calls a map-set write makes (replace, unlink, fsync), counted on a dry run."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-c", _KILLER.format(folder=str(folder), kill_at=-1)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    return int(r.stdout.split()[-1])


_KILLER = """
import os, signal
from vinemap.io import atomic
n = [0]
def counted(f):
    def g(*a, **k):
        if n[0] == {kill_at}:
            os.kill(os.getpid(), signal.SIGKILL)
        n[0] += 1
        return f(*a, **k)
    return g
for name in ("replace", "unlink", "fsync"):
    setattr(atomic.os, name, counted(getattr(os, name)))
import tests_atomic_sets as t
atomic.write_map_set({folder!r}, "m", t.NEW, t.make_yaml, overwrite=True)
print("steps", n[0])
"""


@pytest.fixture
def old_map(tmp_path, monkeypatch):
    import sys

    folder = tmp_path / "maps"
    atomic.write_map_set(folder, "m", _set(b"old"), _yaml)
    # the subprocesses import the new map's files from here
    helper = tmp_path / "tests_atomic_sets.py"
    helper.write_text("import sys\nsys.path.insert(0, %r)\nfrom test_atomic import _set, _yaml as make_yaml\n"
                      "NEW = _set(b'new')\n" % os.path.dirname(__file__))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(tmp_path), os.path.dirname(__file__)] + sys.path))
    return folder


def test_map_set_names_its_generation(old_map):
    assert _which_map(old_map) == ("old", [])
    names = sorted(p.name for p in old_map.iterdir())
    tag = atomic.generation_tag(_set(b"old"))
    assert names == sorted(["m.yaml", f"m.{tag}.pgm", f"m.{tag}_vineyard.png", f"m.{tag}_rows.geojson"])
    with pytest.raises(OutputExistsError, match=r"m\.yaml: output exists"):
        atomic.write_map_set(old_map, "m", _set(b"new"), _yaml)
    atomic.write_map_set(old_map, "m", _set(b"new"), _yaml, overwrite=True)
    assert _which_map(old_map) == ("new", [])  # the superseded generation is removed


def test_map_set_killed_at_every_step_holds_the_old_map_or_the_new_one(old_map):
    """SIGKILL at each write, fsync, rename and removal: the YAML always names whole files of one map; the next
    write removes the orphans."""
    import shutil
    import signal
    import subprocess
    import sys

    n = _steps(old_map.parent / "dry")  # a fresh folder: the same steps bar the removals
    n += 3  # the old map's three files are removed after the commit
    seen = []
    for k in range(n):
        folder = old_map.parent / f"k{k}"
        shutil.copytree(old_map, folder)
        r = subprocess.run([sys.executable, "-c", _KILLER.format(folder=str(folder), kill_at=k)],
                           capture_output=True, text=True)
        assert r.returncode == -signal.SIGKILL, (k, r.stderr)
        which, others = _which_map(folder)
        seen.append(which)
        # besides the map the YAML names: only temporaries, files of the other generation, the record of the
        # generations in flight and the lock file (its flock died with the process)
        tags = {atomic.generation_tag(_set(b"old")), atomic.generation_tag(_set(b"new"))}
        assert all((p.startswith(".m.") and p.endswith(".tmp")) or p in (atomic.LOCK_NAME, ".m.vinemap-pending")
                   or p.split("_")[0].split(".")[1] in tags
                   for p in others), (k, others)
        # the next write of this map cleans up whatever the killed one left
        atomic.write_map_set(folder, "m", _set(b"new"), _yaml, overwrite=True)
        assert _which_map(folder) == ("new", [])
    assert seen[0] == "old" and seen[-1] == "new" and "old" in seen and "new" in seen


@pytest.mark.parametrize("call", ["replace", "fsync"])
def test_map_set_failing_at_every_step_keeps_the_old_map(old_map, monkeypatch, call):
    """A rename refused (EBUSY on a bind-mounted YAML, EPERM with chattr +i) or a write failing at any step:
    the old map stays whole and nothing of the new one is left."""
    import errno
    import shutil

    before = sorted(p.name for p in old_map.iterdir())
    real = getattr(os, call)
    outcomes = set()
    for k in range(8 if call == "replace" else 6):
        folder = old_map.parent / f"{call}{k}"
        shutil.copytree(old_map, folder)
        n = [0]

        def failing(*a, k=k, **kw):
            if n[0] == k:
                raise OSError(errno.EBUSY, "Device or resource busy")
            n[0] += 1
            return real(*a, **kw)

        monkeypatch.setattr(atomic.os, call, failing)
        try:
            atomic.write_map_set(folder, "m", _set(b"new"), _yaml, overwrite=True)
            failed = False
        except VinemapError as exc:
            failed = True
            assert "Device or resource busy" in str(exc) and ".tmp" not in str(exc)
        finally:
            monkeypatch.setattr(atomic.os, call, real)
        which, others = _which_map(folder)
        outcomes.add(failed)
        if failed:
            assert which == "old" and sorted(p.name for p in folder.iterdir()) == before, k
        else:  # the commit went through (the failure hit an fsync of the folder or nothing at all)
            assert which == "new" and others == [], k
    assert outcomes == {True, False}


def test_build_whose_yaml_cannot_be_replaced_keeps_the_old_map(tmp_path, monkeypatch):
    """`vinemap build --overwrite` when the YAML's rename is refused (a bind-mounted YAML: EBUSY): the old
    map, pictures included, is left exactly as it was, with a one-line error naming the YAML."""
    import errno

    from click.testing import CliRunner

    from conftest import SAMPLE
    from vinemap.cli import main

    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--vineyard-only"])
    assert r.exit_code == 0, r.output
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    real = os.replace

    def busy(src, dst):
        if str(dst).endswith(".yaml"):
            raise OSError(errno.EBUSY, "Device or resource busy")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", busy)
    r = CliRunner().invoke(main, ["build", str(SAMPLE), "-o", str(tmp_path), "--rows", "--overwrite"])
    assert r.exit_code == 1
    assert r.output.strip().splitlines()[-1] == \
        f"Error: {tmp_path / 'sample_tile.yaml'}: cannot write (Device or resource busy)"
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def _build_generation(folder):
    """The tag in the names of a built map's files, after checking it is the SHA-256 tag of the very bytes
    the YAML names (so the PGM, pictures and rows are one build's) and that the map reads."""
    from vinemap.io.mapfile import map_files, read_map
    from vinemap.pipeline import _build_suffixes

    files = map_files(folder / "sample_tile.yaml")
    data = {kind: p.read_bytes() for kind, p in files.items()}
    for kind, p in files.items():  # the georeference sidecars beside each picture and the PGM
        if p.suffix in (".png", ".pgm"):
            stem = p.name[: -len(p.suffix)]
            for side, name in (("_world", stem + (".pgw" if p.suffix == ".png" else ".wld")),
                               ("_prj", stem + ".prj"), ("_aux", p.name + ".aux.xml")):
                if (folder / name).is_file():
                    data[kind + side] = (folder / name).read_bytes()
    parts = [(suffix, data[key]) for key, suffix in _build_suffixes(data)]
    tag = atomic.generation_tag(parts)
    assert all(p.name.startswith(f"sample_tile.{tag}") for p in files.values()), files
    read_map(folder / "sample_tile.yaml")
    return tag


@pytest.mark.slow
def test_build_killed_at_every_rename_holds_one_whole_map(tmp_path):
    """The issue's reproduction: `strace -e inject=rename:signal=SIGKILL:when=K vinemap build ... --overwrite`
    at the first, a middle and the last file's rename and at the YAML's (the unit tests above kill at every
    step); the YAML always names one build's whole files, and the next build leaves only its own."""
    import shutil
    import signal
    import subprocess

    from conftest import SAMPLE

    strace = shutil.which("strace")
    if strace is None:
        pytest.skip("strace is not installed (it injects the SIGKILL)")
    vinemap = shutil.which("vinemap")
    assert vinemap, "the vinemap command is installed"
    old = tmp_path / "old"
    subprocess.run([vinemap, "build", str(SAMPLE), "-o", str(old), "--vineyard-only"], check=True,
                   capture_output=True)
    old_tag = _build_generation(old)
    from conftest import map_folder_names

    cmd = [vinemap, "build", str(SAMPLE), "--rows", "--overwrite", "-o"]
    seen = []
    dry = tmp_path / "dry"  # the --rows build renames each of its files into place, the YAML last
    subprocess.run(cmd + [str(dry)], check=True, capture_output=True)
    n = len(map_folder_names(dry / "sample_tile.yaml"))
    for k in (1, 5, n - 1, n):  # the first, a middle and the last file, then the YAML
        folder = tmp_path / f"k{k}"
        shutil.copytree(old, folder)
        calls = "rename,renameat,renameat2"
        r = subprocess.run([strace, "-f", "-o", os.devnull, "-e", f"trace={calls}", "-e",
                            f"inject={calls}:signal=SIGKILL:when={k}"] + cmd + [str(folder)], capture_output=True)
        if r.returncode == 0:  # fewer renames than k: the build completed
            seen.append("done")
            continue
        assert r.returncode in (-signal.SIGKILL, 128 + signal.SIGKILL, 137), r.stderr[-500:]
        seen.append("old" if _build_generation(folder) == old_tag else "new")
        subprocess.run(cmd + [str(folder)], check=True, capture_output=True)
        assert sorted(p.name for p in folder.iterdir()) == map_folder_names(folder / "sample_tile.yaml")
    assert seen == ["old"] * 4  # the YAML's rename is stopped before it happens


def test_cleanup_removes_only_this_maps_own_generations(tmp_path):
    """Files that merely look tagged (a user's field.20240612.png, another map named field.20240612) survive a
    build of map "field", fresh or --overwrite; an untagged field_mosaic.vrt of the user's survives too."""
    import shutil

    from click.testing import CliRunner

    from conftest import SAMPLE
    from vinemap.cli import main

    for ext in (".png", ".pgw", ".prj"):
        shutil.copy(SAMPLE.with_suffix(ext), tmp_path / f"field.20240612{ext}")
    (tmp_path / "field_mosaic.vrt").write_text("<VRTDataset/>")
    (tmp_path / "field.deadbeef.jpeg").write_bytes(b"mine")
    r = CliRunner().invoke(main, ["build", str(tmp_path / "field.20240612.png"), "-o", str(tmp_path),
                                  "--vineyard-only"])
    assert r.exit_code == 0, r.output
    other = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    for args in ([], ["--overwrite"], ["--overwrite", "--min-area", "2"]):
        r = CliRunner().invoke(main, ["build", str(tmp_path / "field.20240612.png"), "-o", str(tmp_path),
                                      "--vineyard-only", "--name", "field", *args])
        assert r.exit_code == 0, r.output
        names = {p.name for p in tmp_path.iterdir()}
        assert set(other) <= names  # the other map, the user's tile and files: all there, unchanged
        assert all((tmp_path / n).read_bytes() == b for n, b in other.items())
        from conftest import map_folder_names

        mine = set(map_folder_names(tmp_path / "field.yaml"))
        assert names == set(other) | mine  # and of map "field", only its current generation


def test_overwrite_keeps_another_map_named_like_a_generation(tmp_path):
    """Issue 23: `--overwrite` of map "m" deleted the YAML of another map named "m.TAG" (TAG: m's own current
    generation), orphaning that map's files. Only m's own generation files go; the other map stays whole."""
    folder = tmp_path / "maps"
    atomic.write_map_set(folder, "m", _set(b"old"), _yaml)
    tag = atomic.generation_tag(_set(b"old"))
    other = f"m.{tag}"
    atomic.write_map_set(folder, other, _set(b"oth"), _yaml)
    atomic.write_map_set(folder, f"{other}_vineyard", _set(b"vin"), _yaml)
    import yaml

    def others():
        out = {}
        for n in (other, f"{other}_vineyard"):
            doc = yaml.safe_load((folder / f"{n}.yaml").read_text())
            for f in [f"{n}.yaml", doc["image"], *doc["files"].values()]:
                out[f] = (folder / f).read_bytes()
        return out

    before = others()
    atomic.write_map_set(folder, "m", _set(b"new"), _yaml, overwrite=True)
    assert _which_map(folder)[0] == "new"
    assert others() == before


@pytest.mark.parametrize("writer", ["map_set", "files"])
def test_failed_write_leaves_no_empty_folder(tmp_path, monkeypatch, writer):
    """Issue 23: a failed build (disk full, a name too long) left the output folder it created behind, empty.
    The folders a failed write created are removed again; a folder that existed before stays."""
    (tmp_path / "kept").mkdir()

    def full(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(atomic.os, "fsync", full)
    for out in (tmp_path / "a" / "b" / "c", tmp_path / "kept"):
        with pytest.raises(VinemapError, match="No space left on device"):
            if writer == "map_set":
                atomic.write_map_set(out, "m", _set(b"new"), _yaml)
            else:
                write_files_atomically([(out / "a.pgm", b"x"), (out / "a.yaml", b"y")])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["kept"]
    assert list((tmp_path / "kept").iterdir()) == []


def test_ctrl_c_as_the_yaml_is_renamed_reports_the_committed_map(tmp_path, monkeypatch):
    """Issue 23: Ctrl-C just as the YAML was renamed (held, then raised after the commit) reported
    "interrupted" and exit 130 for a map that was whole. The map is reported, with a warning, exit 0."""
    import signal

    import numpy as np
    from click.testing import CliRunner
    from PIL import Image

    from conftest import SAMPLE, map_folder_names
    from vinemap.cli import main

    t = tmp_path / "t.png"
    Image.fromarray(np.array(Image.open(SAMPLE))[:64, :64]).save(t)
    out = tmp_path / "out"
    real = os.replace

    def replace(a, b):
        real(a, b)
        if str(b).endswith(".yaml"):
            os.kill(os.getpid(), signal.SIGINT)  # held by the renames' deferral

    monkeypatch.setattr(atomic.os, "replace", replace)
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(out), "--resolution", "0.25", "--origin", "0", "0",
                                  "--crs", "EPSG:25830"])
    assert r.exit_code == 0, r.output
    assert "interrupted after the map was written" in r.output and str(out / "t.yaml") in r.output
    assert sorted(p.name for p in out.iterdir()) == map_folder_names(out / "t.yaml")
    assert not atomic.take_interrupt()
    # Ctrl-C as the first of the map's files is renamed: held until the YAML is in place too, so the same
    calls = []

    def replace_early(a, b):
        calls.append(b)
        if str(b).endswith(".pgm"):
            os.kill(os.getpid(), signal.SIGINT)
        real(a, b)

    monkeypatch.setattr(atomic.os, "replace", replace_early)
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(out), "--resolution", "0.25", "--origin", "0", "0",
                                  "--crs", "EPSG:25830", "--overwrite", "--vineyard-only"])
    assert r.exit_code == 0 and "interrupted after the map was written" in r.output, r.output
    assert sorted(p.name for p in out.iterdir()) == map_folder_names(out / "t.yaml")
    # Ctrl-C before the renames (as the pending record is written): interrupted, the old map stays
    before = (out / "t.yaml").read_bytes()
    calls.clear()

    def replace_pending(a, b):
        if str(b).endswith("vinemap-pending"):
            os.kill(os.getpid(), signal.SIGINT)
        real(a, b)

    monkeypatch.setattr(atomic.os, "replace", replace_pending)
    r = CliRunner().invoke(main, ["build", str(t), "-o", str(out), "--resolution", "0.25", "--origin", "0", "0",
                                  "--crs", "EPSG:25830", "--overwrite"])
    assert r.exit_code == 130 and "Error: interrupted" in r.output, r.output
    assert (out / "t.yaml").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == map_folder_names(out / "t.yaml")


@pytest.mark.parametrize("name", ["it's", 'say "vines"', "two\nlines", "colon: and # hash"])
def test_superseded_generations_of_a_name_with_a_quote_or_newline_are_removed(tmp_path, name):
    """Issue 23: a map whose name holds a quote or a newline (which its YAML quotes or escapes) never had its
    superseded generations removed: the YAML's image: was read with a regular expression. It is parsed now."""
    import numpy as np
    from click.testing import CliRunner
    from PIL import Image

    from conftest import SAMPLE, map_folder_names
    from vinemap.cli import main

    t = tmp_path / "t.png"
    Image.fromarray(np.array(Image.open(SAMPLE))[:64, :64]).save(t)
    out = tmp_path / "out"
    base = ["build", str(t), "-o", str(out), "--name", name, "--resolution", "0.25", "--origin", "0", "0",
            "--crs", "EPSG:25830"]
    for extra in ([], ["--overwrite", "--vineyard-only"], ["--overwrite"]):
        r = CliRunner().invoke(main, base + extra)
        assert r.exit_code == 0, r.output
        assert sorted(p.name for p in out.iterdir()) == map_folder_names(out / f"{name}.yaml")
