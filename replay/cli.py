"""The ``gbe`` command line.

Each subcommand lives in its own module ``gbe_filters.replay.cmd_<name>`` exposing
``register(subparsers)``; heavy imports happen inside the command's ``run`` so
that ``gbe --help`` stays fast.  Every user error becomes one line on stderr and
exit code 2 -- never a traceback.  SIGINT and SIGTERM exit 130 and 143
(:mod:`gbe_filters.replay.interrupts`); any other unexpected exception is a
last-resort single line ``gbe CMD: internal error: TYPE: message`` and exit 1
(``-v`` adds the traceback, for a bug report).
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
    "gbe_filters.replay.cmd_model",
    "gbe_filters.replay.cmd_vehicles",
    "gbe_filters.replay.cmd_compare",
    "gbe_filters.replay.cmd_route",
    "gbe_filters.replay.cmd_net",
    "gbe_filters.replay.cmd_sumo",
    "gbe_filters.replay.cmd_fleet",
)


class OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are a single line on stderr (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("gbe-filters")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "unknown"


def _command_name(module: str) -> str:
    return module.rsplit(".", 1)[1].removeprefix("cmd_")


def _command_of(argv: list[str]) -> str | None:
    """The subcommand an argument list names (its first word after the global options), if it is one."""
    for a in argv:
        if a in ("-v", "--verbose") or (a.startswith("-v") and set(a[1:]) == {"v"}):
            continue
        if a.startswith("-"):
            return None
        return a if any(_command_name(m) == a for m in COMMAND_MODULES) else None
    return None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``gbe`` parser; with ``command`` only that subcommand's module is imported and registered
    (what a run needs: the others' imports and option tables cost a fresh process a tenth of a second)."""
    parser = OneLineParser(prog="gbe", description="Grey-box EV energy model toolbox (gbe-filters).")
    parser.add_argument("--version", action="version", version=f"gbe-filters {_version()}")
    parser.add_argument(
        "-v",
        "--verbose",
        action="count",
        default=0,
        help="log what the library does on stderr (-v: info, -vv: debug)",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)
    for name in COMMAND_MODULES:
        if command is None or _command_name(name) == command:
            importlib.import_module(name).register(sub)
    return parser


def _configure_logging(verbose: int) -> None:
    """The library only logs; the command line decides what is shown (errors, or more with -v)."""
    level = (logging.ERROR, logging.INFO, logging.DEBUG)[min(verbose, 2)]
    logging.basicConfig(level=level, format="gbe: %(name)s: %(message)s", stream=sys.stderr, force=True)
    logging.captureWarnings(
        True
    )  # library and numpy warnings are log records: shown with -v, not beside an error line
    if verbose < 2:
        import os

        # dask configures its loggers when it is imported (later, by gbe fleet): tell it the level first
        os.environ.setdefault("DASK_LOGGING__DISTRIBUTED", "error" if verbose == 0 else "warning")
        for noisy in ("distributed", "asyncio", "matplotlib", "numba"):
            logging.getLogger(noisy).setLevel(max(level, logging.WARNING))


MAX_MESSAGE = 300
"""Characters of an error message shown (a 200 MB log line is never echoed whole)."""


def one_line(text: object) -> str:
    """A message as one line of at most :data:`MAX_MESSAGE` characters (undecodable bytes of a file name,
    Python's surrogate escapes, written as ``\\udcff``: any stream can print it)."""
    s = " ".join(str(text).split())
    s = s.encode("utf-8", "backslashreplace").decode("utf-8")
    return s if len(s) <= MAX_MESSAGE else s[: MAX_MESSAGE - 3] + "..."


def main(argv: list[str] | None = None) -> int:
    from .interrupts import Interrupted, install

    install()
    try:
        words = list(sys.argv[1:] if argv is None else argv)
        parser = build_parser(_command_of(words))
        args = parser.parse_args(words)
    except Interrupted as exc:
        return exc.exit_code
    prog = f"gbe {args.command}"
    _configure_logging(args.verbose)
    try:
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a reader that went away is seen below, not at exit
        return code
    except BrokenPipeError:  # the output's reader went away (gbe ... | head): nothing to say, as POSIX tools
        _drop_stdout()
        return 141
    except GbeError as exc:
        text = one_line(exc)
        if hasattr(args, "allow_extrapolation"):  # the library's keyword, said as this command's option
            text = text.replace("pass allow_extrapolation=True", "pass --allow-extrapolation")
        print(f"{prog}: error: {text}", file=sys.stderr)
        return 2
    except FileNotFoundError as exc:
        print(f"{prog}: error: no such file: {one_line(exc.filename)}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(
            one_line(f"{prog}: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": ")),
            file=sys.stderr,
        )
        return 2
    except (Interrupted, KeyboardInterrupt) as exc:
        print(f"{prog}: interrupted", file=sys.stderr)
        return exc.exit_code if isinstance(exc, Interrupted) else 130
    except MemoryError:
        print(f"{prog}: error: out of memory", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, never a traceback
        logging.getLogger("gbe_filters.replay.cli").debug("internal error", exc_info=True)
        if args.verbose:
            import traceback

            traceback.print_exc()
        print(
            f"{prog}: internal error: {one_line(f'{type(exc).__name__}: {exc}')} (please report it; -v shows the traceback)",
            file=sys.stderr,
        )
        return 1


def _drop_stdout() -> None:
    """Point stdout at /dev/null: what is still buffered for a closed pipe is not flushed at exit (an error)."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # no file descriptor (a test's captured stdout)
        pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
