"""The ``gbe`` command line.

Each subcommand lives in its own module ``gbe_filters.replay.cmd_<name>`` exposing
``register(subparsers)``; heavy imports happen inside the command's ``run`` so
that ``gbe --help`` stays fast.  Every user error becomes one line on stderr and
exit code 2 -- never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from gbe_filters.errors import GbeError

COMMAND_MODULES: tuple[str, ...] = (
    "gbe_filters.replay.cmd_demo",
    "gbe_filters.replay.cmd_replay",
    "gbe_filters.replay.cmd_play",
    "gbe_filters.replay.cmd_stream",
    "gbe_filters.replay.cmd_fit",
    "gbe_filters.replay.cmd_validate",
    "gbe_filters.replay.cmd_vehicles",
    "gbe_filters.replay.cmd_compare",
    "gbe_filters.replay.cmd_route",
    "gbe_filters.replay.cmd_sumo",
    "gbe_filters.replay.cmd_fleet",
)


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single line on stderr (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")



def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gbe-filters")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(prog="gbe", description="Grey-box EV energy model toolbox (gbe-filters).")
    parser.add_argument("--version", action="version", version=f"gbe-filters {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what the library does on stderr (-v: info, -vv: debug)")  # fmt: skip
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _configure_logging(verbose: int) -> None:
    """The library only logs; the command line decides what is shown (errors, or more with -v)."""
    level = (logging.ERROR, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="gbe: %(name)s: %(message)s", stream=sys.stderr, force=True)
    if verbose < 2:
        for noisy in ("distributed", "asyncio", "matplotlib", "numba"):
            logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"gbe {args.command}"
    _configure_logging(args.verbose)
    try:
        return int(args.func(args) or 0)
    except GbeError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"{prog}: error: no such file: {exc.filename}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"{prog}: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
