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
    assert outs[0] == outs[1] and len(outs[0]) == 7  # YAML included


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
    from vinemap.io.atomic import LOCK_NAME, folder_lock

    with folder_lock(tmp_path):
        assert (tmp_path / LOCK_NAME).exists()
        with pytest.raises(VinemapError, match="another vinemap process has been writing into this folder"):
            write_files_atomically([(tmp_path / "a.yaml", b"y")], lock_timeout=0.2)
        assert not (tmp_path / "a.yaml").exists()
    assert not (tmp_path / LOCK_NAME).exists()  # released and removed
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
