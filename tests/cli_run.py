"""Run the ``gbe`` command line in-process: exit code, stdout and stderr (argparse's exits included)."""

from __future__ import annotations

from gbe_filters.replay.cli import main


def gbe(capsys, *argv) -> tuple[int, str, str]:
    """``gbe ARGV...`` (each argument str()-ed): (exit code, stdout, stderr)."""
    try:
        code = main([*map(str, argv)])
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err
