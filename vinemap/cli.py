"""The ``vinemap`` command line: thin click functions over the library."""

from __future__ import annotations

import click

from . import __version__
from ._cli_common import VinemapGroup, configure_logging


@click.group(cls=VinemapGroup, context_settings={"help_option_names": ["-h", "--help"]},
             lazy_commands=lambda: COMMANDS, load_command=lambda name: load_command(name))
@click.version_option(__version__, prog_name="vinemap")
@click.option("-v", "--verbose", count=True, help="More log output on stderr (repeatable).")
@click.option("-q", "--quiet", count=True, help="Less log output; no progress bars.")
@click.pass_context
def main(ctx: click.Context, verbose: int, quiet: int) -> None:
    """vinemap: vineyard maps for ground robots from aerial imagery.

    \b
    $ vinemap build tile.png -o maps/         # segment + ROS map (YAML + PGM)
    $ vinemap check maps/tile.yaml            # can a robot plan on it?
    """
    ctx.meta["vinemap.quiet"] = quiet
    ctx.meta["vinemap.verbose"] = verbose
    configure_logging(verbose, quiet)
    _keep_freed_memory()
    _small_gdal_cache()


def _small_gdal_cache() -> None:
    """GDAL keeps decoded raster blocks in a cache of 5 % of the RAM by default; the builds read each
    window once, so that is memory held for nothing: 128 MB unless GDAL_CACHEMAX is set.  Only the
    command line (and vinemap's dask tasks) do this: a library should not change its host's GDAL."""
    import os

    os.environ.setdefault("GDAL_CACHEMAX", "128")


def _keep_freed_memory() -> None:
    """Let glibc reuse freed large blocks instead of unmapping them.

    Dense segmentation allocates many strip-sized temporaries; returning each to
    the kernel and faulting fresh pages back in costs more than the work on VMs
    (measured: numpy passes over a 5 MP strip ~40 % faster).  Only the command
    line does this: a library should not change its host's allocator.  Builds
    in blocks give the freed heap back between blocks (``malloc_trim``), so a
    block's peak does not come on top of the last one's.
    """
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6")
        libc.mallopt(-3, 1 << 30)  # M_MMAP_THRESHOLD: blocks up to 1 GiB come from the heap
        libc.mallopt(-1, 1 << 31)  # M_TRIM_THRESHOLD: keep up to 2 GiB of freed heap for reuse
    except (OSError, AttributeError):
        pass


def _verbosity(ctx: click.Context, param: click.Parameter, value: int) -> int:
    """-v/-q given after the subcommand count as if given before it."""
    if value:
        root = ctx.find_root()
        key = f"vinemap.{param.name}"
        root.meta[key] = root.meta.get(key, 0) + value
        configure_logging(root.meta.get("vinemap.verbose", 0), root.meta.get("vinemap.quiet", 0))
    return value


#: every subcommand: name -> (the module that defines it, the first line of its help).  A command's
#: module is imported when the command runs (or its help is shown), so ``vinemap --help`` and the first
#: line of work load only what the command needs (measured: 0.85 s for ``vinemap --help`` with every
#: command module imported, on a busy 2-core VM).  tests/test_api.py checks the lines against the commands.
COMMANDS = {
    "build": ("_cli_segment", "Segment a tile and write a ROS map_server map (NAME.yaml + NAME.TAG.pgm) and pictures."),
    "check": ("_cli_plan", "Check that a robot can plan on a map: A* and OMPL must agree."),
    "cover": ("_cli_cover", "Plan a route that drives every corridor of a row map once."),
    "evaluate": ("_cli_segment", "Score a model on a tile with a label mask (every non-void pixel)."),
    "info": ("_cli_maps", "Describe a ROS map_server map: size, resolution, origin, extent, cell shares, CRS."),
    "plan": ("_cli_plan", "Plan a collision-free path on a map and report its length."),
    "segment": ("_cli_segment", "Per-pixel vineyard probability and class maps of a tile, as PNG pictures."),
    "train": ("_cli_segment", "Train a segmentation model on tiles with label masks."),
}


def load_command(name: str) -> click.Command | None:
    """The subcommand ``name`` (its module imported), with the shared -v/-q options; None if unknown."""
    if name not in COMMANDS:
        return None
    if name in main.commands:
        return main.commands[name]
    import importlib

    module = importlib.import_module(f".{COMMANDS[name][0]}", __package__)
    for cmd in module.COMMANDS:
        if cmd.name in main.commands:
            continue
        cmd.params += [
            click.Option(["-v", "--verbose"], count=True, expose_value=False, callback=_verbosity,
                         help="More log output on stderr (repeatable; also before the command)."),
            click.Option(["-q", "--quiet"], count=True, expose_value=False, callback=_verbosity,
                         help="Less log output; no progress bars."),
        ]
        main.add_command(cmd)
    return main.commands.get(name)
