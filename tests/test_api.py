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


def test_vinemap_help_loads_no_command_module():
    """`vinemap --help` lists the commands from vinemap.cli.COMMANDS and imports none of their modules, nor
    numpy (issue 24: start-up within 0.3 s); a command's own help loads its module only."""
    code = ("import sys\nfrom vinemap.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "loaded = sorted(m for m in sys.modules if m.startswith('vinemap._cli_') and m != 'vinemap._cli_common'"
            " or m == 'numpy')\nassert not loaded, loaded\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "build     Segment a tile" in r.stdout and "train     Train a segmentation model" in r.stdout
    code = ("import sys\nfrom vinemap.cli import main\ntry:\n    main(['info', '--help'])\nexcept SystemExit:\n"
            "    pass\nassert 'vinemap._cli_maps' in sys.modules and 'vinemap._cli_segment' not in sys.modules\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "Describe a ROS map_server map" in r.stdout


def test_the_command_table_matches_the_commands():
    """Each command's first help line as vinemap.cli.COMMANDS lists it, and every command listed."""
    import importlib

    import click

    from vinemap.cli import COMMANDS, load_command

    defined = {}
    for module in {m for m, _ in COMMANDS.values()}:
        for cmd in importlib.import_module(f"vinemap.{module}").COMMANDS:
            defined[cmd.name] = module
    assert defined == {name: module for name, (module, _) in COMMANDS.items()}
    for name, (_, line) in COMMANDS.items():
        assert load_command(name).get_short_help_str(500) == click.utils.make_default_short_help(line, 500), name
    assert load_command("nope") is None
