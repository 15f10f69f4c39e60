"""``dbw-bridge replay LOG... --config FILE [--out DIR]``: logs through the bridge, in log time.

Offline (the default) it writes ``DIR/commands.log``, ``DIR/signals.csv``,
``DIR/summary.json`` and, with ``--report``, ``DIR/report.png`` (see
:mod:`dbw_bridge.replay` and docs/replay.md). With ``--to-bus`` it plays one
log onto a python-can bus in real time, like can-utils' canplayer. With
``--jobs N`` or ``--scheduler ADDRESS`` every log is replayed on its own, in
parallel on Dask, into ``DIR/<log>/`` plus a fleet summary (docs/fleet.md).

A folder written by ``dbw-bridge run --record`` is a recording: its calls are
made again through this build's core and compared with what the daemon sent
(:mod:`dbw_bridge.recording_replay`); exit 1 when a frame differs.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import logging
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from dbw_bridge.canlog import CAN_EFF_FLAG, MAX_TIME_GAP_S, check_can_id, merge_logs
from dbw_bridge.cli import EXIT_FAILED, EXIT_OK, _fleet, interrupted_status
from dbw_bridge.cli._args import flag_errors, number, output_dir
from dbw_bridge.config import BridgeConfig, BusConfig, load_config
from dbw_bridge.errors import BusError, UsageError
from dbw_bridge.clock import MonotonicClock
from dbw_bridge.replay import ReplayOptions, play_to_bus, replay

if TYPE_CHECKING:
    from dbw_bridge.recording import Recording

# A recording's modules (and through them the bridge and python-can) are imported when a recording is
# replayed: a plain log's ``--decode-only`` needs none of them (see dbw_bridge.canlog, imports).

log = logging.getLogger(__name__)


def _ids(text: str) -> set[int]:
    """``100,1A0,18FF0010x``: hex ids; an ``x`` suffix (or 8 digits) marks a 29-bit id."""
    result = set()
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        digits = item[2:] if item.lower().startswith("0x") else item
        extended = digits.endswith(("x", "X")) or len(digits) == 8
        try:
            value = int(digits.rstrip("xX"), 16)
            check_can_id(value, extended=extended)
        except ValueError as error:
            problem = error if digits.rstrip("xX") and not str(error).startswith("invalid") else \
                f"expected a hex id, got {item!r}"
            raise argparse.ArgumentTypeError(str(problem)) from None
        result.add(value | CAN_EFF_FLAG if extended else value)
    return result


#: Flags of the offline replay and of --to-bus that the other mode would ignore (flag -> attribute).
OFFLINE_ONLY = {"--decode-only": "decode_only", "--compare": "compare", "--report": "report",
                "--tx-channel": "tx_channel", "--count-all-ids": "count_all_ids"}
BUS_ONLY = {"--channel": "channel", "--rate": "rate", "--only-ids": "only_ids", "--exclude-ids": "exclude_ids"}


def add_subparser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "replay",
        help="replay CAN logs through the bridge in log time (or onto a bus)",
        description="Replay LOG... (candump -L, asc, blf, trc, csv, ...) through the bridge of --config "
                    "in log time and write commands.log, signals.csv and summary.json into --out; "
                    "or, with --to-bus, play one log onto a CAN bus in real time. A folder recorded by "
                    "`dbw-bridge run --record DIR` is replayed call by call and compared with what the daemon "
                    "sent, byte for byte (exit 1 on a difference).",
    )
    parser.add_argument("logs", nargs="+", metavar="LOG",
                        help="CAN log files (merged in time order), or one recording folder; with "
                             "--jobs/--scheduler: files, folders and globs, each log replayed on its own")
    parser.add_argument("--config", metavar="FILE",
                        help="YAML config, or a bundled one by name (reference); not needed with --to-bus; "
                        "for a recording, default: the one it was made with")
    parser.add_argument("--dbc", help="DBC file (overrides the config's dbc:)")
    parser.add_argument("--out", type=output_dir, default="replay-out", metavar="DIR",
                        help="output directory (default: %(default)s)")
    parser.add_argument("--log-channel", action="append", metavar="CH",
                        help="replay only frames of this log channel (repeatable)")
    parser.add_argument("--start", type=number(), metavar="T", help="first log time to replay [s]")
    parser.add_argument("--end", type=number(), metavar="T", help="last log time to replay [s] (inclusive)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--decode-only", action="store_true",
                      help="decode the configured inputs only: one signals.csv row per frame")
    mode.add_argument("--compare", nargs="?", const=True, default=False, metavar="REF_DIR",
                      help="compare the log's command frames with what the bridge computes now; for a "
                      "recording: list every frame that differs (differences.csv) and the signals; in a "
                      "fleet replay, --compare REF_DIR compares every log's commands with the fleet run in REF_DIR")
    parser.add_argument("--tolerance", type=number(minimum=0.0), default=1e-9,
                        help="--compare: a difference above this is a divergence (default: %(default)s)")
    parser.add_argument("--skip-bad-lines", action="store_true",
                        help="skip and count malformed log lines (and a cut last frame)")
    parser.add_argument("--allow-time-gaps", action="store_true",
                        help=f"accept neighbouring frames more than {MAX_TIME_GAP_S:g} s of log time apart "
                             "(default: an error naming the line)")
    parser.add_argument("--count-all-ids", action="store_true",
                        help="read and count every id (slower; default: only the configured ids)")
    parser.add_argument("--report", action="store_true", help="also write report.png (needs matplotlib)")
    parser.add_argument("--tx-channel", help="channel written in commands.log (default: the log's first)")
    parser.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    _fleet.add_engine_arguments(parser, "replay every log on its own, in parallel: ")
    bus = parser.add_argument_group("onto a bus")
    bus.add_argument("--to-bus", action="store_true", help="play the log onto a bus in real time")
    bus.add_argument("--interface", default="socketcan", help="python-can interface (default: %(default)s)")
    bus.add_argument("--channel", help="bus channel, e.g. vcan0")
    bus.add_argument("--rate", type=number(above=0.0), help="playback speed factor (default: 1)")
    bus.add_argument("--only-ids", type=_ids, metavar="IDS", help="send only these hex ids (comma-separated)")
    bus.add_argument("--exclude-ids", type=_ids, metavar="IDS", help="never send these hex ids")
    parser.set_defaults(func=_run)


class _Progress:
    """A one-line progress display on stderr: frames, log time, frames/s (wall clock, display only)."""

    def __init__(self, stream=sys.stderr) -> None:
        self.stream = stream
        self.started = time.monotonic()
        self.shown = False

    def __call__(self, frames: int, log_time: float) -> None:
        elapsed = max(time.monotonic() - self.started, 1e-9)
        self.stream.write(f"\r{frames:>12,} frames  log t={log_time:.3f}  {frames / elapsed:>10,.0f} frames/s")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")


def _check_mode(args: argparse.Namespace) -> None:
    """A flag of the other mode is a contradiction, not something to ignore silently."""
    mode, others = ("--to-bus", OFFLINE_ONLY) if args.to_bus else (None, BUS_ONLY)
    for flag, attribute in others.items():
        if getattr(args, attribute) not in (None, False):
            if mode is None:
                raise UsageError(f"{flag}: only with --to-bus (playing the log onto a bus)")
            raise UsageError(f"--to-bus: cannot be combined with {flag} (an offline replay's option)")


def _options(args: argparse.Namespace) -> ReplayOptions:
    """The replay options of the flags; every check is ReplayOptions' own (both modes use it)."""
    with flag_errors({"start": "--start", "end": "--end", "tolerance": "--tolerance",
                      "tx_channel": "--tx-channel", "compare": "--compare"}):
        return ReplayOptions(
            channels=frozenset(args.log_channel) if args.log_channel else None,
            start=args.start,
            end=args.end,
            decode_only=args.decode_only,
            compare=args.compare is True,  # a REF_DIR is the fleet's (cli/_fleet.py)
            tolerance=args.tolerance,
            skip_bad_lines=args.skip_bad_lines,
            count_all_ids=args.count_all_ids,
            report=args.report,
            tx_channel=args.tx_channel,
            max_time_gap=None if args.allow_time_gaps else MAX_TIME_GAP_S,
        )


def _run(args: argparse.Namespace) -> int:
    fleet = _fleet.is_fleet_run(args)
    _check_mode(args)
    folders = [] if fleet else [Path(p) for p in args.logs if Path(p).is_dir()]  # a fleet takes folders of logs
    if folders:
        if len(args.logs) != 1:
            raise UsageError(f"{folders[0]}: a folder (a recording) is replayed on its own, not with other logs")
        if args.to_bus:  # its received traffic, never the sent frames (those are in the sidecars)
            from dbw_bridge.recording import Recording

            args.logs = [str(s.log) for s in Recording(folders[0]).segments if s.log is not None]
            return _run_to_bus(args, _options(args))
        return _run_recording(args, folders[0])
    options = _options(args)
    if fleet:
        return _fleet.run_replay(args, options)
    if args.to_bus:
        return _run_to_bus(args, options)
    if not args.config:
        raise UsageError("--config: required (except with --to-bus)")
    config = load_config(args.config, dbc=args.dbc)
    show = not args.no_progress and sys.stderr.isatty()
    progress = _Progress() if show else None
    try:
        result = replay(args.logs, config, args.out, options, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    summary = result.summary
    frames = summary["frames"]
    print(f"{frames['replayed']} frames replayed ({frames['bad_lines_skipped']} bad lines skipped), "
          f"outputs in {result.out_dir}{' (PARTIAL)' if result.partial else ''}")
    if "cycles" in summary:
        print(f"{summary['cycles']} cycles, final state {summary['final_state']}, "
              f"{len(summary['transitions'])} transitions")
    for message, reasons in summary["e2e_rejections"].items():
        for reason, count in reasons.items():
            print(f"  rejected {message} {reason}: {count}")
    if "compare" in summary:
        _print_compare(summary["compare"])
    clamped = {log: t for log, t in summary["time"]["logs"].items() if t["backwards"]}
    for log_path, t in clamped.items():
        print(f"  {log_path}: {t['backwards']} frame(s) earlier than the frame before (first at {t['first']}), "
              "replayed at that frame's time")
    if summary["time"]["silences_skipped"]:
        first = summary["time"]["first_silence"]
        print(f"  {summary['time']['silences_skipped']} silence(s) longer than {summary['time']['max_silence_s']:g} s "
              f"of log time: the rest of their cycles skipped (first after {first['from']:.6f})")
    return interrupted_status() if result.partial else EXIT_OK


def _recording_config(args: argparse.Namespace, recording: Recording) -> BridgeConfig:
    """--config, or the config file the recording's first run was made with (if it is still there, unchanged)."""
    from dbw_bridge.recording_replay import config_mismatches

    if args.config:
        return load_config(args.config, dbc=args.dbc)
    header = recording.runs[0].headers[0]
    path = (header.get("config") or {}).get("path")
    if not path or not Path(path).is_file():
        raise UsageError(f"--config: required (the recording was made with {path or 'an unknown config'}, "
                         "which is not here)")
    config = load_config(path, dbc=args.dbc)
    if config_mismatches(header, config):
        raise UsageError(f"--config: required ({path} or its DBC or calibration changed since the recording; "
                         "give the config to replay with)")
    log.info("replaying with %s, the config the recording was made with", path)
    return config


def _run_recording(args: argparse.Namespace, folder: Path) -> int:
    from dbw_bridge.recording import Recording
    from dbw_bridge.recording_replay import RecordingReplayOptions, replay_recording

    plain_only = [flag for flag, given in (
        ("--decode-only", args.decode_only), ("--log-channel", args.log_channel),
        ("--skip-bad-lines", args.skip_bad_lines), ("--count-all-ids", args.count_all_ids),
        ("--tx-channel", args.tx_channel), ("--allow-time-gaps", args.allow_time_gaps)) if given]
    if plain_only:
        raise UsageError(f"{plain_only[0]}: for plain logs only, not the recording {folder} "
                         f"(its segments {folder}/*.log are plain candump logs)")
    recording = Recording(folder)
    if not recording.runs:
        raise UsageError(f"{folder}: a directory, but not a recording (no dbw-*.calls sidecars in it)")
    if args.start is not None and args.end is not None and args.end < args.start:
        raise UsageError(f"--end: {args.end} is before --start {args.start}")
    config = _recording_config(args, recording)
    options = RecordingReplayOptions(compare=args.compare, start=args.start, end=args.end, report=args.report)
    show = not args.no_progress and sys.stderr.isatty()
    progress = _Progress() if show else None
    try:
        result = replay_recording(folder, config, args.out, options, progress=progress)
    finally:
        if progress is not None:
            progress.close()
    summary = result.summary
    segments = sum(len(r["segments"]) for r in summary["runs"])
    print(f"recording {folder}: {len(summary['runs'])} run(s), {segments} segment(s), {summary['cycles']:,} cycles, "
          f"{summary['frames']['fed']:,} frames fed; outputs in {result.out_dir}{' (PARTIAL)' if result.partial else ''}")
    for note in summary["caveats"]:
        print(f"  note: {note}")
    comparison = summary["comparison"]
    if not comparison["frames"]:  # e.g. a crash before the first record: 0 frames are not "identical"
        print("nothing to compare: the recording holds no frame the core returned (no recorded cycle sent one)")
    elif comparison["identical"]:
        print(f"identical: the {comparison['frames']:,} frames this build's core returned are the recorded ones, "
              "byte for byte")
    else:
        first = comparison["first_difference"]
        print(f"DIFFERENT: {comparison['frames_different']:,} of {comparison['frames']:,} frames "
              f"({comparison['cycles_different']:,} cycles) differ from the recording; first at "
              f"{first['time']:.6f} (run {first['run']}, cycle {first['cycle']}): {first['message']} "
              f"recorded {first['recorded'] or '-'} replayed {first['replayed'] or '-'} {_signal_text(first)}")
        if args.compare:
            print(f"  {'signal':<36} {'frames':>8} {'max abs':>12}  first divergence")
            for name, d in comparison["signals"].items():
                print(f"  {name:<36} {d['frames']:>8} {d['max_abs']:>12.6g}  {d['first_divergence']:.6f}")
            for entry in comparison["listed"][:20]:
                print(f"  {entry['time']:.6f} cycle {entry['cycle']} {entry['message']}: {_signal_text(entry)}")
            print(f"  every difference: {result.out_dir / 'differences.csv'}")
    if result.partial:
        return interrupted_status()
    return EXIT_OK if comparison["identical"] else EXIT_FAILED


def _signal_text(entry: dict) -> str:
    return ", ".join(f"{name} {old!r} -> {new!r}" for name, (old, new) in entry["signals"].items())


def _print_compare(compare: dict) -> None:
    print(f"compare (tolerance {compare['tolerance']:g}): paired {compare['paired']}, "
          f"unpaired {compare['unpaired']}")
    print(f"  {'signal':<36} {'frames':>8} {'max abs':>12} {'rms':>12}  first divergence")
    for name, d in compare["signals"].items():
        first = "-" if d["first_divergence"] is None else f"{d['first_divergence']:.6f}"
        print(f"  {name:<36} {d['frames']:>8} {d['max_abs']:>12.6g} {d['rms']:>12.6g}  {first}")


def _run_to_bus(args: argparse.Namespace, options: ReplayOptions) -> int:
    import can

    from dbw_bridge.runtime.bus import check_interface

    if not args.channel:
        raise UsageError("--channel: required with --to-bus")
    check_interface(BusConfig(interface=args.interface, channel=args.channel), where="--interface")
    frames = merge_logs(args.logs, skip_bad_lines=args.skip_bad_lines, max_time_gap=options.max_time_gap)
    with contextlib.closing(frames):
        first = next(frames, None)  # the logs open (and their first frame parses) before the bus does
        try:
            bus = can.Bus(interface=args.interface, channel=args.channel)
        except (can.CanError, OSError, ValueError, ImportError) as error:
            raise BusError(f"cannot open {args.interface} {args.channel}: {error}") from error
        channels = options.channels
        selected = (f for f in itertools.chain(() if first is None else (first,), frames)
                    if (channels is None or str(f.channel) in channels)
                    and (options.start is None or f.timestamp >= options.start)
                    and (options.end is None or f.timestamp <= options.end))
        with bus:
            result = play_to_bus(selected, bus, MonotonicClock(), rate=1.0 if args.rate is None else args.rate,
                                 only_ids=args.only_ids, exclude_ids=args.exclude_ids)
    print(f"sent {result.sent} frames ({result.skipped} skipped, {result.errors} send errors), "
          f"worst lateness {result.max_lateness * 1e3:.3f} ms{' (interrupted)' if result.partial else ''}")
    return interrupted_status() if result.partial else EXIT_OK
