"""The ``dbw-bridge`` command line: one module per subcommand, listed here.

Each subcommand module has ``add_subparser(subparsers)`` which registers its
parser and sets ``func`` to a ``_run(args) -> int``. Logging is configured here
only. Without ``--debug`` a :class:`~dbw_bridge.errors.DbwError` is printed as
one ``error: ...`` line with exit status 2; with it, the traceback is shown.

Exit codes: 0 success, 1 the command ran but its checks failed, 2 bad input
(config, DBC, log, arguments), 130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

from dbw_bridge import __version__
from dbw_bridge.errors import DbwError

#: Subcommand modules, in the order ``--help`` lists them.
SUBCOMMANDS: tuple[str, ...] = (
    "dbw_bridge.cli.check_config",
    "dbw_bridge.cli.decode",
    "dbw_bridge.cli.run",
    "dbw_bridge.cli.replay",
    "dbw_bridge.cli.calibrate",
    "dbw_bridge.cli.bench",
    "dbw_bridge.cli.sim",
)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="dbw-bridge",
        description="CAN-bus drive-by-wire bridge: longitudinal control over a DBC-described bus.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks and debug logging")
    parser.add_argument(
        "--log-level",
        default="INFO",
        choices=("DEBUG", "INFO", "WARNING", "ERROR"),
        help="logging threshold (default: %(default)s)",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in SUBCOMMANDS:
        importlib.import_module(name).add_subparser(subparsers)
    return parser


def configure_logging(level: str, json_format: bool = False) -> None:
    """Configure stdlib logging for a command-line run (stderr)."""
    handler = logging.StreamHandler(sys.stderr)
    if json_format:
        from dbw_bridge.logfmt import JsonFormatter

        handler.setFormatter(JsonFormatter())
    else:
        handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``dbw-bridge`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    configure_logging(
        "DEBUG" if args.debug else args.log_level,
        json_format=getattr(args, "log_format", "text") == "json",
    )
    try:
        return int(args.func(args))
    except DbwError as error:
        if args.debug:
            raise
        print(f"error: {error}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        if args.debug:
            raise
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
