"""The first run on a machine says that it compiles numba kernels instead of pausing silently."""

import importlib
import logging
import sys


def test_cold_cache_is_noted_once_and_warm_cache_is_silent(tmp_path, monkeypatch):
    from vinemap import _jit

    (tmp_path / "jitmod.py").write_text("import numba\n\n@numba.njit(cache=True)\ndef f(x):\n    return x + 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("jitmod")
    assert _jit.cache_is_cold(mod.f)
    monkeypatch.setattr(_jit, "_noted", set())
    records = []
    handler = logging.Handler()
    handler.emit = records.append
    log = logging.getLogger("vinemap")  # the CLI's logger does not propagate: listen on it
    log.addHandler(handler)
    monkeypatch.setattr(log, "level", logging.DEBUG)
    try:
        _jit.note_compile("the test kernel", mod.f)
        _jit.note_compile("the test kernel", mod.f)  # once per process
    finally:
        log.removeHandler(handler)
    notes = [r for r in records if r.levelno == _jit.NOTE]
    assert [r.getMessage() for r in notes] == [
        "compiling the test kernel for this machine (first run only: a few seconds; numba caches the result)"]
    assert mod.f(1) == 2
    assert not _jit.cache_is_cold(mod.f)  # compiled in this process
    del sys.modules["jitmod"]
    fresh = importlib.import_module("jitmod")  # as a later run would: nothing compiled yet, the cache is on disk
    assert not fresh.f.signatures and not _jit.cache_is_cold(fresh.f)


def test_notes_show_by_default_and_not_under_quiet():
    from vinemap._cli_common import configure_logging
    from vinemap._jit import NOTE

    log = logging.getLogger("vinemap")
    try:
        configure_logging(0, 0)
        assert log.isEnabledFor(NOTE)
        configure_logging(0, 1)
        assert not log.isEnabledFor(NOTE) and not log.isEnabledFor(logging.WARNING)
    finally:
        configure_logging(0, 0)
