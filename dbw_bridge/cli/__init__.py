"""The ``dbw-bridge`` command line: one module per subcommand, listed here, and its one error boundary.

Each subcommand module has ``add_subparser(subparsers)`` which registers its
parser and sets ``func`` to a ``_run(args) -> int``. Logging is configured here
only. :func:`main` is the error boundary of every subcommand (see
:func:`run_command`); without ``--debug``:

- a :class:`~dbw_bridge.errors.DbwError` (config, DBC, log, file, flag) or an
  ``OSError`` naming a file is one ``error: <path or flag>[:line or key]: <problem>``
  line, exit 2; a bad flag is the same one line (not argparse's usage text);
- any other exception is one line and "run with --debug for the traceback", exit 1;
- a closed standard output (``dbw-bridge check-config x.yaml | head -1``) ends
  quietly with 141, as a Unix tool killed by SIGPIPE;
- SIGINT (Ctrl-C) at any moment, the imports at start-up included, ends with 130
  and SIGTERM with 143, without a traceback: both raise :class:`Interrupted`
  (a KeyboardInterrupt), so every ``with`` block cleans up the same way. During
  the subcommands' imports the signal is held until they are done (there is
  nothing to clean up yet, and a third-party ``except:`` could swallow it).

This module imports only the standard library (and :mod:`dbw_bridge.errors`),
so the handlers are in place before the subcommands' heavy imports.

Exit codes: see :data:`EXIT_CODES` (the README lists the same).
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import gc
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from types import FrameType
from typing import NoReturn

from dbw_bridge import __version__
from dbw_bridge.errors import DbwError, UsageError

#: Subcommand modules, in the order ``--help`` lists them.
SUBCOMMANDS: tuple[str, ...] = (
    "dbw_bridge.cli.check_config",
    "dbw_bridge.cli.decode",
    "dbw_bridge.cli.run",
    "dbw_bridge.cli.replay",
    "dbw_bridge.cli.calibrate",
    "dbw_bridge.cli.bench",
    "dbw_bridge.cli.tune",
    "dbw_bridge.cli.sim",
)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 128 + signal.SIGINT  # 130
EXIT_TERMINATED = 128 + signal.SIGTERM  # 143
EXIT_BROKEN_PIPE = 128 + signal.SIGPIPE  # 141

#: What each exit status means, for every subcommand (``run`` adds 3: no bus at start with --no-retry).
EXIT_CODES: dict[int, str] = {
    EXIT_OK: "success",
    EXIT_FAILED: "the command ran but its checks failed, or an unexpected internal error",
    EXIT_BAD_INPUT: "bad input: config, DBC, log, file, flags",
    EXIT_INTERRUPTED: "interrupted (SIGINT, Ctrl-C)",
    EXIT_BROKEN_PIPE: "the standard output was closed (a pipe's reader went away)",
    EXIT_TERMINATED: "terminated (SIGTERM)",
}

log = logging.getLogger(__name__)


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; ``signum`` says which. A KeyboardInterrupt, so every shell's
    Ctrl-C handling (replay's partial outputs, atomic files' clean-up) applies to SIGTERM too."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


_last_signal: int | None = None
#: While the subcommands are imported a signal is only recorded, and raised once the imports are
#: done: an exception inside a third-party import can be swallowed by its bare ``except:``.
_deferring = False


def interrupted_status() -> int:
    """The exit status of a run that an interrupt ended: 130 (SIGINT) or 143 (SIGTERM)."""
    return 128 + (_last_signal or signal.SIGINT)


def _raise_interrupted(signum: int, frame: FrameType | None) -> None:
    global _last_signal
    _last_signal = signum
    if not _deferring:
        raise Interrupted(signum)


def _raise_deferred() -> None:
    """End the start-up phase: raise the signal that arrived during it, if one did."""
    global _deferring
    _deferring = False
    if _last_signal is not None:
        raise Interrupted(_last_signal)


@contextlib.contextmanager
def _interrupt_handlers() -> Iterator[None]:
    """SIGINT and SIGTERM raise :class:`Interrupted` while the command runs (main thread only);
    the previous handlers are restored afterwards (tests call :func:`main` in-process)."""
    global _last_signal
    _last_signal = None
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _raise_interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


class ArgumentParser(argparse.ArgumentParser):
    """argparse, but a bad flag is one :class:`UsageError` line naming the flag, not a usage dump."""

    def error(self, message: str) -> NoReturn:
        message = message.removeprefix("argument ")
        raise UsageError(f"{message} (see {self.prog} --help)")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every subcommand registered (imports the subcommand modules), or only
    ``command``'s when its module is named after it: a command does not pay for the others' imports."""
    parser = ArgumentParser(
        prog="dbw-bridge",
        description="CAN-bus drive-by-wire bridge: longitudinal control over a DBC-described bus.",
        epilog="Exit codes: " + "; ".join(f"{code} {text}" for code, text in EXIT_CODES.items()) + ".",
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
    only = [name for name in SUBCOMMANDS if name.rsplit(".", 1)[1].replace("_", "-") == command]
    for name in only or SUBCOMMANDS:
        importlib.import_module(name).add_subparser(subparsers)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The subcommand named in ``argv`` (the first word that is not a top-level option or its value)."""
    words = iter(argv)
    for word in words:
        if word == "--log-level":
            next(words, None)
        elif not word.startswith("-"):
            return word
    return None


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


def one_line(text: str) -> str:
    """``text`` on one line: its lines joined with ``; `` (a cantools message can have several)."""
    return "; ".join(part.strip() for part in str(text).splitlines() if part.strip())


def _say(text: str) -> None:
    """Write one line to stderr; a closed stderr is not worth another exception."""
    with contextlib.suppress(OSError, ValueError):
        print(text, file=sys.stderr, flush=True)


def _silence_stdout() -> None:
    """After a broken pipe: point stdout at /dev/null so the interpreter's final flush stays quiet."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        return  # not a real file (a test's capture)
    with contextlib.suppress(OSError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, fd)
        os.close(devnull)


def _report(error: Exception) -> int:
    """The one stderr line for ``error``, and the exit status it means."""
    if isinstance(error, DbwError):
        _say(f"error: {one_line(str(error))}")
        return EXIT_BAD_INPUT
    if isinstance(error, OSError) and error.errno == errno.EPIPE:
        _silence_stdout()
        return EXIT_BROKEN_PIPE
    if isinstance(error, OSError) and error.filename is not None:
        # a file the program could not read or write that no layer named: still bad input
        text = error.strerror or str(error)
        _say(f"error: {os.fsdecode(error.filename)}: {text[:1].lower()}{text[1:]}")
        return EXIT_BAD_INPUT
    log.debug("unexpected error", exc_info=True)
    _say(f"error: internal error: {type(error).__name__}: {one_line(str(error))} "
         "(run with --debug for the traceback)")
    return EXIT_FAILED


def run_command(make_parser: Callable[[], argparse.ArgumentParser], argv: Sequence[str] | None = None,
                *, own_process: bool | None = None) -> int:
    """Parse ``argv`` with ``make_parser()`` and run the chosen ``func`` inside the error boundary.

    Returns the exit status (see the module docstring); with ``--debug`` errors propagate with
    their traceback instead. ``own_process`` (default: ``argv`` not given): this is the process's
    own command, whose start-up objects may be frozen out of the garbage collector (see below).
    """
    global _deferring
    # The subcommand's imports make about 10^5 objects that live as long as the process: the cyclic
    # garbage collector is paused while they are made, and when this is the process's own command
    # they are frozen out of its later passes (gc.freeze), which otherwise traverse them again and
    # again: 20-30 ms of a 0.7 s ``replay --decode-only`` (gc.callbacks). A caller that runs commands
    # in its own process (the tests) keeps its collector as it was.
    own_process = argv is None if own_process is None else own_process
    argv = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in argv  # before parsing, which may itself fail
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level  # restored at the end: main() called in-process
    try:
        with _interrupt_handlers():
            try:
                _deferring = True
                collecting = gc.isenabled()
                gc.disable()
                try:
                    parser = make_parser()
                finally:
                    if collecting:
                        gc.enable()
                    if own_process:
                        gc.freeze()
                    _raise_deferred()
                args = parser.parse_args(argv)
                debug = bool(getattr(args, "debug", False))
                configure_logging(
                    "DEBUG" if debug else getattr(args, "log_level", "INFO"),
                    json_format=getattr(args, "log_format", "text") == "json",
                )
                code = int(args.func(args))
                sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's last flush
                if _last_signal is not None and code == EXIT_OK:
                    return interrupted_status()  # a signal some library swallowed: say it was interrupted
                return code
            except KeyboardInterrupt:
                if debug:
                    raise
                _say("interrupted" if _last_signal in (None, signal.SIGINT) else "terminated")
                return interrupted_status()
            except BrokenPipeError:
                _silence_stdout()
                return EXIT_BROKEN_PIPE
            except Exception as error:
                if debug:
                    raise
                return _report(error)
    except KeyboardInterrupt:  # a second signal while the first was being reported
        if debug:
            raise
        return interrupted_status()
    finally:
        root.handlers[:] = handlers
        root.setLevel(level)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``dbw-bridge`` with ``argv`` (default: ``sys.argv[1:]``); return the exit status."""
    own_process = argv is None
    argv = list(sys.argv[1:] if argv is None else argv)
    return run_command(lambda: build_parser(_command_of(argv)), argv, own_process=own_process)
