"""Shared pieces of the command line: the error policy and shared options.

Every subcommand is a thin click function.  Errors vinemap raises on purpose
(:class:`~vinemap.errors.VinemapError`) become one line on stderr::

    Error: <what is wrong, naming the file or option>

with exit status 1 (runtime failure) or 2 (:class:`~vinemap.errors.UsageError`,
bad option values, click usage errors).  Results (written paths, reports) go
to stdout; logging goes to stderr.
"""

from __future__ import annotations

import logging
import sys

import click

from .errors import UsageError, VinemapError

log = logging.getLogger("vinemap")


class VinemapGroup(click.Group):
    """click group that turns vinemap errors into one-line messages and loads its commands lazily.

    ``lazy_commands`` returns name -> (module, first help line) of every subcommand and ``load_command``
    imports one; the group's help lists the commands from those lines without importing any.
    """

    def __init__(self, *args, lazy_commands=None, load_command=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._lazy_commands = lazy_commands or dict
        self._load_command = load_command

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(set(super().list_commands(ctx)) | set(self._lazy_commands()))

    def get_command(self, ctx: click.Context, cmd_name: str):
        cmd = super().get_command(ctx, cmd_name)
        if cmd is None and self._load_command is not None:
            cmd = self._load_command(cmd_name)
        return cmd

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        lazy = self._lazy_commands()
        names = self.list_commands(ctx)
        if not names:
            return
        limit = formatter.width - 6 - max(len(n) for n in names)
        rows = []
        for name in names:
            if name in lazy and name not in self.commands:
                rows.append((name, click.utils.make_default_short_help(lazy[name][1], limit)))
            else:
                cmd = self.get_command(ctx, name)
                if cmd is not None and not cmd.hidden:
                    rows.append((name, cmd.get_short_help_str(limit)))
        with formatter.section("Commands"):
            formatter.write_dl(rows)

    def _subcommand_context(self, ctx: click.Context) -> click.Context:
        """A context of the subcommand that ran, so a usage error shows that command's usage line."""
        name = ctx.invoked_subcommand
        cmd = self.get_command(ctx, name) if name else None
        return click.Context(cmd, info_name=name, parent=ctx) if cmd is not None else ctx

    def invoke(self, ctx: click.Context):
        try:
            result = super().invoke(ctx)
            atomic = sys.modules.get("vinemap.io.atomic")
            if atomic is not None and atomic.take_interrupt():  # Ctrl-C as the map's YAML was renamed
                log.warning("interrupted after the map was written: it is whole, as listed above")
            return result
        except UsageError as exc:
            raise click.UsageError(str(exc), ctx=self._subcommand_context(ctx)) from None
        except VinemapError as exc:
            raise click.ClickException(str(exc)) from None
        except KeyboardInterrupt:
            click.echo("Error: interrupted", err=True)
            sys.exit(130)
        except MemoryError:
            raise click.ClickException("out of memory; try a smaller tile, or a GeoTIFF (read in strips)") from None
        except OSError as exc:
            # Unexpected I/O failures (disk full, permission denied) still get one line.
            name = f" {exc.filename!s}:" if getattr(exc, "filename", None) else ""
            raise click.ClickException(f"{name} {exc.strerror or exc}".strip()) from None
        except (click.ClickException, click.exceptions.Exit, click.exceptions.Abort, SystemExit):
            raise
        except Exception as exc:  # a bug: still one line, the traceback with -v
            log.info("internal error", exc_info=True)
            raise click.ClickException(
                f"internal error: {type(exc).__name__}: {exc} (run with -v for details and please report it)"
            ) from None


def configure_logging(verbose: int, quiet: int) -> None:
    """Map -v/-q counts onto the ``vinemap`` logger on stderr."""
    from ._jit import NOTE

    level = NOTE - 10 * verbose + 10 * quiet  # notes and warnings by default; -q: errors only
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(levelname)s: %(message)s"))
    log.handlers[:] = [handler]
    log.setLevel(max(logging.DEBUG, min(level, logging.CRITICAL + 10)))
    log.propagate = False


def show_progress(ctx: click.Context | None = None) -> bool:
    """Progress bars only when stderr is a terminal and not under -q."""
    ctx = ctx or click.get_current_context(silent=True)
    quiet = ctx.find_root().meta.get("vinemap.quiet", 0) if ctx else 0
    return sys.stderr.isatty() and not quiet


def finite_float(name: str, *, min_value: float | None = None, min_inclusive: bool = True,
                 max_value: float | None = None):
    """click callback: a finite float within bounds, else a usage error naming the option."""

    def callback(ctx, param, value):
        if value is None:
            return value
        values = value if isinstance(value, tuple) else (value,)
        for v in values:
            if v != v or v in (float("inf"), float("-inf")):
                raise click.BadParameter(f"{name} == {v}, must be a finite number.")
            if min_value is not None and (v < min_value or (not min_inclusive and v == min_value)):
                op = ">=" if min_inclusive else ">"
                raise click.BadParameter(f"{name} == {v}, must be {op} {min_value}.")
            if max_value is not None and v > max_value:
                raise click.BadParameter(f"{name} == {v}, must be <= {max_value}.")
        return value

    return callback


def short_text(value, limit: int = 40) -> str:
    """*value* as text for a message, cut to ``limit`` characters (a 300-digit number is not echoed whole)."""
    text = str(value)
    return text if len(text) <= limit else f"{text[:20]}...({len(text)} characters)"


def cpu_count() -> int:
    """The CPUs this process may run on."""
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


class BoundedInt(click.ParamType):
    """click type: a whole number in ``min..max`` (``max`` may be a function of nothing, read when the option
    is parsed, with ``why`` saying where it comes from); a bad value is shown shortened."""

    name = "integer"

    def __init__(self, min: int | None = None, max=None, why=""):
        self.min, self._max, self.why = min, max, why

    @property
    def max(self) -> int | None:
        return self._max() if callable(self._max) else self._max

    def convert(self, value, param, ctx):
        if isinstance(value, int) and not isinstance(value, bool):
            v = value
        else:
            try:
                v = int(str(value).strip())
            except ValueError:  # not a number, or more than 4300 digits
                self.fail(f"{short_text(value)!s} is not a whole number", param, ctx)
        lo, hi = self.min, self.max
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            span = f"{lo if lo is not None else ''}..{hi if hi is not None else ''}"
            why = self.why() if callable(self.why) else self.why
            self.fail(f"{short_text(v)} is not in the range {span}{why}", param, ctx)
        return v

    def __repr__(self) -> str:
        return f"BoundedInt({self.min}, {self._max})"


def echo_path(path) -> None:
    """Print one written path on stdout (the result of a command)."""
    click.echo(str(path))



class progress_bar:
    """Context manager giving a ``progress(done, total)`` callback (tqdm on a terminal), or None.

    ``done`` and ``total`` count units of work (pixels times support-vector
    blocks for segmentation), so the bar shows the share done and the time
    left, not a rate in those units.
    """

    def __init__(self, desc: str):
        self.desc = desc
        self.bar = None

    def __enter__(self):
        if not show_progress():
            return None
        from tqdm import tqdm

        def update(done, total):
            if self.bar is None:
                self.bar = tqdm(total=100, desc=self.desc, file=sys.stderr, leave=False,
                                bar_format="{desc}: {percentage:3.0f}%|{bar}| [{elapsed}<{remaining}]")
            self.bar.n = min(100.0, 100.0 * done / max(total, 1))
            self.bar.refresh()

        return update

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        return False
