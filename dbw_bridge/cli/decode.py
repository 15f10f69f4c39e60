"""``dbw-bridge decode LOG``: a recorded log as CSV, through the bridge's receive path.

Two views, one table format (:mod:`dbw_bridge.decode`, the same as ``replay --decode-only``'s
``signals.csv``): one row per frame, ``timestamp,channel,message,e2e`` then the values.

- ``--config FILE``: the config's roles (SI units, enums as the bridge's names), every frame
  E2E-checked as the bridge checks it;
- ``--dbc FILE [--messages NAME ...]`` (or ``--config`` with ``--messages``): every signal of the
  DBC's messages (all, or those named), as ``MESSAGE.SIGNAL`` columns, like cantools' ``decode``
  but on whole arrays; a message the config configures is E2E-checked, any other is
  ``NOT_PROTECTED`` (a frame shorter than the DBC's length is ``BAD_DLC``).

Like cantools' ``decode``, a bad log line stops with ``file:line`` unless ``--skip-bad-lines``.
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import sys
from collections.abc import Iterator, Sequence
from typing import IO

from dbw_bridge.canlog import MAX_TIME_GAP_S
from dbw_bridge.cli._args import output_file
from dbw_bridge.codec import DbcCodec
from dbw_bridge.config import BridgeConfig, load_config
from dbw_bridge.decode import DecodeTable, receive_batch, role_table, signal_table
from dbw_bridge.e2e import make_scheme
from dbw_bridge.errors import UsageError
from dbw_bridge.fileio import atomic_write
from dbw_bridge.inputs import RxMessage, build_rx_messages, config_rx, signal_readings
from dbw_bridge.replay import decode_columns, open_batch_sources

log = logging.getLogger(__name__)


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "decode",
        help="decode a CAN log into CSV: the config's roles, or any message of a DBC",
        description="Decode LOG (candump -L, asc, blf, trc, csv, ...) into CSV: the roles of --config, or "
                    "the signals of a DBC's messages (--dbc, --messages). One row per frame.",
    )
    parser.add_argument("log", metavar="LOG", help="CAN log file")
    parser.add_argument("--config", metavar="FILE", help="YAML config, or a bundled one by name (reference)")
    parser.add_argument("--dbc", help="DBC file (with --config: overrides the config's dbc:)")
    parser.add_argument("--messages", nargs="+", metavar="NAME",
                        help="decode every signal of these messages (names or frame ids); "
                             "without --config: default all messages of --dbc")
    parser.add_argument("--out", type=_csv_out, default="-", metavar="CSV",
                        help="output CSV, written atomically (default: standard output)")
    parser.add_argument("--channel", help="only frames of this channel (e.g. can0)")
    parser.add_argument("--skip-bad-lines", action="store_true",
                        help="skip and count malformed log lines (and a cut last frame)")
    parser.add_argument("--allow-time-gaps", action="store_true",
                        help=f"accept neighbouring frames more than {MAX_TIME_GAP_S:g} s of log time apart")
    parser.set_defaults(func=_run)


def _csv_out(text: str) -> str:
    return text if text == "-" else str(output_file(text))


@contextlib.contextmanager
def _output(path: str) -> Iterator[IO[str]]:
    if path == "-":
        yield sys.stdout
    else:
        with atomic_write(path) as handle:
            yield handle


def _message_keys(names: Sequence[str]) -> list[str | int]:
    """Names as given; a number (``0x0B4``, ``180``) as a frame id."""
    keys: list[str | int] = []
    for name in names:
        try:
            keys.append(int(name, 0))
        except ValueError:
            keys.append(name)
    return keys


def _signal_messages(config: BridgeConfig | None, dbc: str | None, names: Sequence[str] | None,
                     ) -> list[RxMessage]:
    """The messages of the DBC-wide view, with the config's E2E for those it configures."""
    path = dbc if dbc is not None else str(config.dbc_path)  # type: ignore[union-attr]
    codec = DbcCodec.from_file(path, _message_keys(names) if names else None)
    result = []
    for layout in codec.messages:
        readings = signal_readings(layout)
        if config is not None and layout.name in config.messages and layout.frame_id in config.codec:
            rx = config_rx(config, layout.name, readings)
            result.append(RxMessage(codec, layout.name, rx.scheme, readings, rx.max_counter_delta))
        else:
            result.append(RxMessage(codec, layout.name, make_scheme("none", layout.length), readings,
                                    exact_length=False))
    return result


def _run(args: argparse.Namespace) -> int:
    if args.config is None and args.dbc is None:
        raise UsageError("--config: give --config FILE (its roles) or --dbc FILE (its messages' signals)")
    config = load_config(args.config, dbc=args.dbc) if args.config is not None else None
    table: DecodeTable
    if config is not None and not args.messages:
        rx = build_rx_messages(config)
        table = role_table(decode_columns(config)[4:])
    else:
        messages = _signal_messages(config, args.dbc, args.messages)
        rx = {m.frame_id: m for m in messages}
        table = signal_table(messages)
    receive = receive_batch(rx)
    ids = {m.can_id for m in rx.values()}
    gap = None if args.allow_time_gaps else MAX_TIME_GAP_S
    channels = frozenset({args.channel}) if args.channel else None
    frames = 0
    with open_batch_sources([args.log], ids, skip_bad_lines=args.skip_bad_lines, max_time_gap=gap,
                            channels=channels) as (batches, sources), _output(args.out) as out:
        header = table.header  # written with the first rows: a log that fails to parse prints nothing
        for batch in batches:
            frames += len(batch)
            rows = table.text(batch, receive(batch))
            out.write(header)
            header = ""
            out.write(rows)
        out.write(header)
        bad = sum(s.bad_lines for s in sources)
    log.info("%d frames decoded, %d bad lines skipped", frames, bad)
    for message, counts in sorted(receive.counts().items()):
        for status, count in counts.items():
            log.info("  %s:%s: %d", message, status, count)
    return 0
