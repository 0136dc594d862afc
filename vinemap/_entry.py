"""The ``vinemap`` console script: Ctrl-C while the command line loads is one line and exit 130.

The command line's own handler (:class:`vinemap._cli_common.VinemapGroup`)
exists only once :mod:`vinemap.cli` is imported; a Ctrl-C in that first
fraction of a second used to print the import's 30-line traceback.
"""

from __future__ import annotations

import sys


def run() -> None:
    """Import the command line and run it."""
    try:
        from .cli import main
    except KeyboardInterrupt:
        sys.stderr.write("Error: interrupted\n")
        sys.exit(130)
    main()
