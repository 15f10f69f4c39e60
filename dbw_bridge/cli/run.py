"""``dbw-bridge run --config FILE``: the real-time daemon on a CAN bus (see docs/daemon.md).

This module does flags and signals only; the work is in :mod:`dbw_bridge.runtime`.

Exit codes: 0 clean stop (SIGINT/SIGTERM), 1 the daemon failed while running
(its receive thread died: a bug), 2 bad config or flags (including an unknown
interface or a bus option that cannot be applied), 3 the bus could not be
opened at start with ``--no-retry``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import logging
import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

from dbw_bridge.bridge import Bridge
from dbw_bridge.cli._args import flag_errors, number
from dbw_bridge.config import BusConfig, load_config
from dbw_bridge.errors import BusError, UsageError
from dbw_bridge.runtime import Daemon, DaemonOptions, StatusLine, make_bus_factory, receive_filters
from dbw_bridge.runtime.bus import check_interface
from dbw_bridge.runtime.recorder import Recorder, header_meta

log = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_NO_BUS = 3

_DEFAULTS = DaemonOptions()


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "run",
        help="run the bridge on a CAN bus (the real-time daemon)",
        description="Run the bridge on the CAN bus of --config (flags override its bus: section) "
        "until SIGINT or SIGTERM. Exit codes: 0 clean stop, 1 daemon failure, 2 bad config or flags, "
        "3 bus not available at start with --no-retry.",
    )
    parser.add_argument("--config", required=True, metavar="FILE", help="YAML config, or a bundled one by name (reference)")
    parser.add_argument("--dbc", metavar="PATH", help="DBC file (overrides the config's dbc:)")
    parser.add_argument("--interface", metavar="I",
                        help="python-can interface: socketcan, virtual, pcan, kvaser, slcan, ...")
    parser.add_argument("--channel", metavar="C", help="channel, e.g. can0 (socketcan), PCAN_USBBUS1 (pcan)")
    parser.add_argument("--bitrate", type=number(above=0, integer=True), metavar="B",
                        help="bitrate [bit/s]; on socketcan checked against `ip link`")
    parser.add_argument("--fd", action=argparse.BooleanOptionalAction, default=None,
                        help="CAN FD (default: the config's)")
    parser.add_argument("--listen-only", action="store_true", help="decode and report only, never transmit")
    parser.add_argument("--no-retry", action="store_true", help="exit 3 if the bus cannot be opened at start")
    parser.add_argument("--queue-size", type=number(minimum=1, integer=True), default=_DEFAULTS.queue_size,
                        metavar="N",
                        help="receive queue bound in frames; overflow is counted and logged (default: %(default)s)")
    parser.add_argument("--stats-interval", type=number(minimum=0.0), default=_DEFAULTS.stats_interval, metavar="S",
                        help="log a statistics line every S seconds, 0 never (default: %(default)s)")
    parser.add_argument("--status", choices=("auto", "always", "never"), default="auto",
                        help="live status line on stderr: auto = only on a terminal (default: %(default)s)")
    parser.add_argument("--log-format", choices=("text", "json"), default="text",
                        help="log records as text or one JSON object per line (default: %(default)s)")
    record = parser.add_mutually_exclusive_group()
    record.add_argument("--record", metavar="DIR",
                        help="flight recorder: record every call into the core into DIR (overrides record.dir; "
                        "replay it with `dbw-bridge replay DIR`)")
    record.add_argument("--no-record", action="store_true", help="do not record, even if the config's record.dir is set")
    parser.set_defaults(func=_run)


def bus_config(args: argparse.Namespace, base: BusConfig) -> BusConfig:
    """The config's ``bus:`` section with the flags given on the command line applied."""
    changes: dict[str, Any] = {}
    for flag in ("interface", "channel", "bitrate", "fd"):
        value = getattr(args, flag, None)
        if value is not None:
            changes[flag] = value
    with flag_errors({name: f"--{name}" for name in changes}):
        return dataclasses.replace(base, **changes)


def install_signal_handlers(
    stop: threading.Event, status: StatusLine | None = None
) -> Callable[[int, FrameType | None], None]:
    """SIGINT and SIGTERM set ``stop``; returns the handler (tests call it directly)."""

    def handler(signum: int, frame: FrameType | None) -> None:
        if status is not None:
            status.clear()
        log.info("%s received: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return handler


def _run(args: argparse.Namespace) -> int:
    with flag_errors({"queue_size": "--queue-size", "stats_interval": "--stats-interval"}):
        options = DaemonOptions(
            listen_only=args.listen_only,
            retry=not args.no_retry,
            queue_size=args.queue_size,
            stats_interval=args.stats_interval,
        )
    # the daemon parses its DBC every start and never reads the layouts cache: an entry is integrity-checked,
    # not authenticated, so whoever can write the cache folder could change what the car is sent (docs/safety.md)
    config = load_config(args.config, dbc=args.dbc, use_cache=False)
    bus = bus_config(args, config.bus)
    if args.interface is not None:
        check_interface(bus, where="--interface")
    factory = make_bus_factory(bus, receive_filters(config))
    bridge = Bridge(config)
    status = StatusLine(sys.stderr, enabled={"auto": None, "always": True, "never": False}[args.status])
    if args.record is not None and not args.record.strip():
        raise UsageError("--record: expected a folder, got an empty string")
    record_dir = None if args.no_record else (args.record or config.record.dir)
    recorder = None
    if record_dir is not None:
        recorder = Recorder(config.record, record_dir, header_meta(config, bus, args.listen_only), status=status)
    stop = threading.Event()
    try:
        if recorder is not None:
            recorder.start()  # RecordError (a folder that cannot be used): exit 2 before the bus is touched
        install_signal_handlers(stop, status)
        log.info(
            "dbw-bridge run: %s on %s %s%s, %.0f Hz%s%s",
            config.source, bus.interface, bus.channel, f" at {bus.bitrate} bit/s" if bus.bitrate else "",
            1.0 / config.cycle_time, ", listen-only" if args.listen_only else "",
            f", recording into {record_dir}" if record_dir is not None else "",
        )
        gc.collect()
        gc.freeze()  # long-lived start-up objects out of the collector's way: shorter GC pauses
        with Daemon(factory, bridge, options=options, status=status, recorder=recorder) as daemon:
            daemon.run(stop)
    except BusError as error:
        log.error("%s", error)
        return EXIT_NO_BUS
    except RuntimeError as error:
        log.error("daemon failed: %s", error)
        return EXIT_FAILED
    finally:
        if recorder is not None:
            recorder.close()  # after the daemon's shutdown: its final frames are in the recording
    return EXIT_OK
