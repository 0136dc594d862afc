"""All-or-nothing output writing: old files or new ones, never a mix; the YAML last."""

import os

import pytest

from vinemap.errors import OutputExistsError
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


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError("disk full")])
def test_interrupt_while_writing_keeps_old_files(tmp_path, monkeypatch, exc):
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
    with pytest.raises(type(exc)):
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
