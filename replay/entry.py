"""The ``gbe`` console script: a signal handler before the command line's imports.

A SIGINT or SIGTERM that arrives while :mod:`gbe_filters.replay.cli` and its imports load (the first
~0.1 s of a command) met Python's default handler, whose ``KeyboardInterrupt`` printed a traceback.
:func:`main` installs a handler that exits quietly with ``128 + signal`` first, then imports the
command line, whose :func:`~gbe_filters.replay.cli.main` installs the handlers of
:mod:`gbe_filters.replay.interrupts`.  Only the interpreter's own start-up (before any of this
package's code runs) is left to Python's default.
"""

from __future__ import annotations

import signal
import sys


def _exit_quietly(signum: int, _frame: object) -> None:
    raise SystemExit(128 + signum)


def main() -> int:
    """Run ``gbe`` (see the module docstring); returns the exit code."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, _exit_quietly)
    from gbe_filters.replay.cli import main as cli_main

    return cli_main()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
