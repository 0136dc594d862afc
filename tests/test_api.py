"""The Python API: names, lazy submodules, the package docstring's example, the API reference page."""

import subprocess
import sys

from conftest import ROOT, SAMPLE


def test_package_example_runs_on_the_sample(tmp_path, monkeypatch):
    """The example in vinemap's docstring, run as written on the shipped sample tile."""
    import vinemap

    doc = vinemap.__doc__
    code = doc.split("::", 1)[1].split("\n\n", 2)[1]
    code = "\n".join(line[4:] for line in code.splitlines())
    monkeypatch.chdir(tmp_path)
    (tmp_path / "maps").mkdir()
    env = {"vinemap": vinemap}
    exec(compile(code.replace('"tile.png"', repr(str(SAMPLE))), "vinemap docstring", "exec"), env)
    assert env["result"].length_m >= 180 and env["m"].shape == (800, 800)
    assert len(env["rows"].corridors) > 10 and (tmp_path / "maps" / "tile.yaml").is_file()


def test_submodules_load_on_first_use_and_all_names_resolve():
    code = ("import vinemap, sys\nassert 'vinemap.plan' not in sys.modules\nvinemap.plan.plan\n"
            "from vinemap import *\ng = globals()\nmissing = [n for n in vinemap.__all__ if n not in g]\n"
            "assert not missing, missing\nprint(len(vinemap.__all__))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout) > 30


def test_api_reference_is_up_to_date():
    """docs/api.md is what scripts/make_api_docs.py writes from the current docstrings."""
    sys.path.insert(0, str(ROOT / "scripts"))
    try:
        from make_api_docs import render
    finally:
        sys.path.pop(0)
    assert (ROOT / "docs" / "api.md").read_text() == render(), "run python scripts/make_api_docs.py"


def test_the_command_line_loads_without_the_compiled_kernels():
    """`vinemap --help` and argument errors need click and the command modules, not numba, OMPL or dask
    (issue 24: start-up)."""
    code = ("import sys, vinemap.cli\nheavy = [m for m in ('numba', 'ompl', 'distributed', 'sklearn') "
            "if m in sys.modules]\nassert not heavy, heavy\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
