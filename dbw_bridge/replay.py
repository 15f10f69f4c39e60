"""Offline replay: CAN logs through the :class:`~dbw_bridge.bridge.Bridge` core, in log time.

:func:`replay` is a pure loop over frames: for each frame it first ticks every
control cycle whose time is <= the frame's time (cycle ``k`` is at
``round(t0 + k * cycle_time, 6)``, ``t0`` the first replayed frame's time; the
rounding to microseconds matches candump's resolution, so a command frame read
back from ``commands.log`` lands on the cycle that produced it), then feeds the
frame. There is no wall clock: the same inputs give byte-identical outputs.
Progress reporting is a callback the caller passes in.

Outputs (each written to a temporary file and renamed into place, so a file
is either complete or absent; ``summary.json`` is written last):

- ``commands.log``: the bridge's frames, candump ``-L``, stamped with the cycle time;
- ``signals.csv``: one row per cycle (see :func:`cycle_columns`), or with
  ``decode_only`` one row per decoded frame (see :func:`decode_columns`);
- ``summary.json``: counts, E2E rejections, timeouts, events, comparison;
- ``report.png`` with ``report=True`` and matplotlib installed.

Time: the readers clamp a frame stamped earlier than the one before it to that
frame's time and refuse neighbouring frames more than a day apart (see
:class:`~dbw_bridge.canlog.TimeCheck`; ``summary.json`` reports both per log). A
silence longer than :data:`MAX_SILENCE_S` in the merged stream runs only its first
:data:`MAX_SILENCE_S` of cycles, then jumps to the grid's last cycle before the next
frame: the work of a replay is bounded by its frames, never by a span of log time.

The fast path reads candump logs with :meth:`CandumpReader.iter_raw` restricted
to the ids the config uses, so other ids cost only a glance at their id text
and are not counted per id (``count_all_ids`` reads and counts every id, at
about a third of the speed). Error and remote frames are not replayed.

:func:`play_to_bus` is the other shell: a log onto a python-can bus in real
time (or scaled), paced to absolute deadlines of an injected clock.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import logging
import math
import os
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field, fields
from functools import cache
from operator import attrgetter, itemgetter
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from dbw_bridge.clock import Clock, MonotonicClock
from dbw_bridge.canlog import (
    CAN_EFF_FLAG,
    MAX_TIME_GAP_S,
    CandumpReader,
    Frame,
    FrameBatch,
    MessageFormatter,
    RawFrame,
    check_channel_name,
    format_candump_stamp,
    frame_batches,
    open_log,
    raw_batches,
)
from dbw_bridge.config import BridgeConfig
from dbw_bridge.errors import InvalidValue
from dbw_bridge.fileio import OutputDir, atomic_write
from dbw_bridge.params import check_number
from dbw_bridge.decode import receive_batch, role_table
from dbw_bridge.inputs import STATUS_NAMES, build_rx_messages
from dbw_bridge.safety import DbwState, Fault, fault_names

if TYPE_CHECKING:
    import can

    from dbw_bridge.bridge import Bridge, CycleRecord

# The bridge (and through it python-can) is imported by the full replay and play_to_bus only: a
# ``--decode-only`` process needs neither, and python-can alone is about 0.2 s of CPU at start-up
# (see dbw_bridge.canlog).

log = logging.getLogger(__name__)

__all__ = [
    "Clock",
    "Decimator",
    "OutputFiles",
    "PlayResult",
    "ReplayOptions",
    "ReplayResult",
    "cycle_columns",
    "cycle_row_maker",
    "decode_columns",
    "finish_outputs",
    "open_batch_sources",
    "open_raw_sources",
    "play_to_bus",
    "replay",
    "write_report",
]

_ID_MASK = 0x1FFFFFFF
_FLUSH_ROWS = 4096
#: Events kept in summary.json; later ones are only counted.
MAX_EVENTS = 10_000
#: [s of log time] a silence between frames longer than this runs only this much of its cycles.
MAX_SILENCE_S = 60.0
#: Points kept per series for report.png (decimated by 2 whenever exceeded).
REPORT_POINTS = 20_000
#: Outputs of a replay; those a run does not produce are removed from its folder (an earlier run's,
#: ``sent.log`` and ``differences.csv`` from the replay of a recording).
OUTPUT_NAMES = ("commands.log", "signals.csv", "summary.json", "report.png", "sent.log", "differences.csv")

#: ``progress(frames_so_far, log_time)``, called every ``progress_every`` frames and at the end.
ProgressFn = Callable[[int, float], None]


@dataclass(frozen=True, slots=True)
class ReplayOptions:
    """What to replay and how. Times are log time [s]; ``end`` is inclusive."""

    channels: frozenset[str] | None = None
    start: float | None = None
    end: float | None = None
    decode_only: bool = False
    compare: bool = False
    tolerance: float = 1e-9  # [signal unit] a difference above this is a divergence
    skip_bad_lines: bool = False
    count_all_ids: bool = False
    report: bool = False
    tx_channel: str | None = None  # channel of commands.log; default: the first replayed frame's
    progress_every: int = 1 << 16
    max_time_gap: float | None = MAX_TIME_GAP_S  # [s] between neighbouring frames of a log; None: no limit

    def __post_init__(self) -> None:
        """:raises InvalidValue: ``"field: problem"`` for a bad value or a contradiction."""
        for name in ("start", "end"):
            if getattr(self, name) is not None:
                check_number(getattr(self, name), name)
        if self.start is not None and self.end is not None and self.start > self.end:
            raise InvalidValue("start", f"{self.start!r} is after end {self.end!r}: nothing to replay")
        check_number(self.tolerance, "tolerance", minimum=0.0)
        if self.decode_only and self.compare:
            raise InvalidValue("compare", "needs the full replay, not decode_only")
        if self.tx_channel is not None:
            try:
                check_channel_name(self.tx_channel)
            except ValueError as error:
                raise InvalidValue("tx_channel", str(error)) from None
        if self.progress_every < 1:
            raise InvalidValue("progress_every", f"expected at least 1, got {self.progress_every!r}")
        if self.max_time_gap is not None:
            check_number(self.max_time_gap, "max_time_gap", above=0.0)


@dataclass(slots=True)
class ReplayResult:
    """What :func:`replay` did; ``summary`` is what ``summary.json`` holds."""

    summary: dict[str, Any]
    out_dir: Path
    partial: bool
    written: list[Path] = field(default_factory=list)


def _hex_id(can_id: int) -> str:
    if can_id & CAN_EFF_FLAG:
        return f"0x{can_id & _ID_MASK:08X}x"
    return f"0x{can_id:03X}"


# ---------------------------------------------------------------- sources


class _RawSource:
    """One log as ``(timestamp, channel, can_id, data)`` tuples (CAN_EFF_FLAG on 29-bit ids)."""

    def __init__(self, path: str | os.PathLike[str], ids: set[int] | None, skip_bad_lines: bool,
                 max_time_gap: float | None = MAX_TIME_GAP_S) -> None:
        self.path = Path(path)
        self._ids = ids
        self._reader = open_log(self.path, skip_bad_lines=skip_bad_lines, max_time_gap=max_time_gap)

    @property
    def bad_lines(self) -> int:
        return getattr(self._reader, "bad_lines", 0)

    def time_report(self) -> dict[str, Any]:
        """What the reader's time check saw (frames clamped because they went back in time)."""
        return self._reader.time.report()  # type: ignore[attr-defined]

    def close(self) -> None:
        self._reader.close()  # type: ignore[attr-defined]

    def __iter__(self) -> Iterator[RawFrame]:
        reader = self._reader
        if isinstance(reader, CandumpReader):
            return reader.iter_raw(ids=self._ids)
        return self._from_frames(reader)

    def batches(self) -> Iterator[FrameBatch]:
        """The same frames as numpy batches (a candump log: the whole-array parse)."""
        reader = self._reader
        if isinstance(reader, CandumpReader):
            return reader.batches(ids=self._ids)
        return frame_batches(reader, self._ids)

    def _from_frames(self, reader: Iterable[Frame]) -> Iterator[RawFrame]:
        ids = self._ids
        for frame in reader:
            if frame.is_error or frame.is_remote:
                continue
            can_id = frame.arbitration_id | CAN_EFF_FLAG if frame.is_extended_id else frame.arbitration_id
            if ids is None or can_id in ids:
                channel = frame.channel
                yield frame.timestamp, "" if channel is None else str(channel), can_id, frame.data


@contextlib.contextmanager
def open_raw_sources(paths: Sequence[str | os.PathLike[str]], ids: set[int] | None = None,
                     skip_bad_lines: bool = False, max_time_gap: float | None = MAX_TIME_GAP_S,
                     ) -> Iterator[tuple[Iterator[RawFrame], list[_RawSource]]]:
    """Raw frames of ``paths`` merged in time order (streaming), and the sources (for bad_lines).

    Each log is in time order after the readers' time rule; equal times keep the order of ``paths``.
    """
    with contextlib.ExitStack() as stack:
        sources = []
        for path in paths:
            source = _RawSource(path, ids, skip_bad_lines, max_time_gap)
            stack.callback(source.close)
            sources.append(source)
        if len(sources) == 1:
            frames: Iterator[RawFrame] = iter(sources[0])
        else:
            frames = heapq.merge(*sources, key=itemgetter(0))
        yield frames, sources


@contextlib.contextmanager
def open_batch_sources(paths: Sequence[str | os.PathLike[str]], ids: set[int] | None = None, *,
                       skip_bad_lines: bool = False, max_time_gap: float | None = MAX_TIME_GAP_S,
                       channels: frozenset[str] | None = None, start: float | None = None,
                       end: float | None = None) -> Iterator[tuple[Iterator[FrameBatch], list[_RawSource]]]:
    """The frames of :func:`open_raw_sources` after the channel and time selection, as
    :class:`~dbw_bridge.canlog.FrameBatch` es: one log without a selection is read batch by batch
    (a candump log with the whole-array parse); several logs are merged frame by frame, then batched."""
    if len(paths) == 1 and not channels and start is None and end is None:
        source = _RawSource(paths[0], ids, skip_bad_lines, max_time_gap)
        try:
            yield source.batches(), [source]
        finally:
            source.close()
        return
    with open_raw_sources(paths, ids, skip_bad_lines, max_time_gap) as (frames, sources):
        yield raw_batches(enumerate(_select_frames(frames, channels, start, end), 1)), sources


def _select(frames: Iterator[RawFrame], options: ReplayOptions) -> Iterator[RawFrame]:
    """Channel and time-window selection (a pass-through generator only when asked for)."""
    return _select_frames(frames, options.channels, options.start, options.end)


def _select_frames(frames: Iterator[RawFrame], channels: frozenset[str] | None, start: float | None,
                   end: float | None) -> Iterator[RawFrame]:
    if channels:
        frames = (f for f in frames if f[1] in channels)
    if start is not None:
        frames = _from_time(frames, start)
    if end is not None:
        frames = _until_time(frames, end)
    return frames


def _from_time(frames: Iterator[RawFrame], start: float) -> Iterator[RawFrame]:
    for frame in frames:
        if frame[0] >= start:
            yield frame
            break
    yield from frames


def _until_time(frames: Iterator[RawFrame], end: float) -> Iterator[RawFrame]:
    for frame in frames:
        if frame[0] > end:
            return
        yield frame


# ---------------------------------------------------------------- signals.csv layouts

_CYCLE_RECORD = ("speed", "gear", "pitch", "target_speed", "target_accel")
_COMMAND = ("throttle_pct", "brake_pct", "enable", "accel_cmd")


@cache
def _debug_layout() -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The controller's LonDebug fields and their ``%`` formats (imported here: a ``--decode-only``
    process does not load the controller, see dbw_bridge.control)."""
    from dbw_bridge.control.types import LonDebug

    names = tuple(f.name for f in fields(LonDebug))
    formats = tuple({"float": "%.9g", "bool": "%d", "int": "%d"}.get(str(f.type), "%s") for f in fields(LonDebug))
    return names, formats


def cycle_columns(config: BridgeConfig) -> tuple[str, ...]:
    """Header of the per-cycle ``signals.csv``.

    ``time`` (6 decimals), ``state``, ``faults`` (DBW_STATUS.FAULT_FLAGS as an
    int) and ``fault_names`` (``|``-separated); ``in_<role>``: the last decoded
    value of every configured role in SI units, fresh or not (empty before
    its first frame; flags 0/1, enums as the bridge's names); ``speed`` ..
    ``target_accel``: what the cycle used (fresh and
    plausible, else the bridge's default); ``cmd_*``: the pedal command after
    the envelope; ``dbg_*``: the controller's LonDebug (empty when it did not run).
    Numbers have 9 significant digits (``%.9g``), flags are 0/1.
    """
    return (
        ("time", "state", "faults", "fault_names")
        + tuple(f"in_{role}" for role in config.inputs)
        + _CYCLE_RECORD
        + tuple(f"cmd_{name}" for name in _COMMAND)
        + tuple(f"dbg_{name}" for name in _debug_layout()[0])
    )


def decode_columns(config: BridgeConfig) -> tuple[str, ...]:
    """Header of the decode-only ``signals.csv``: one row per frame of a configured message.

    ``timestamp`` (6 decimals, as in the log), ``channel``, ``message``,
    ``e2e`` (E2EStatus name), then one column per configured role (SI units,
    ``%.9g``; flags 0/1; enums as the bridge's names); a row fills the roles
    its message carries and leaves the others empty, and a rejected frame
    leaves all of them empty.
    """
    return ("timestamp", "channel", "message", "e2e") + tuple(config.inputs)


def _role_format(cfg: Any) -> str:
    """``%`` format of one role's value: enum names as text, flags as 0/1, quantities as %.9g."""
    if cfg.values is not None:
        return "%s"
    if cfg.si_unit == "" and cfg.values is None:
        return "%d"
    return "%.9g"


def _fault_text(faults: int, cache: dict[int, str]) -> str:
    text = cache.get(faults)
    if text is None:
        text = cache[faults] = f"{faults},{fault_names(faults, sep='|', none='')}"
    return text


class Decimator:
    """Keeps at most ~``limit`` evenly spaced points of a stream (memory stays flat)."""

    def __init__(self, limit: int = REPORT_POINTS) -> None:
        self.limit = limit
        self.points: list[tuple[float, ...]] = []
        self.stride = 1
        self._n = 0

    def add(self, point: tuple[float, ...]) -> None:
        if self._n % self.stride == 0:
            self.points.append(point)
            if len(self.points) >= 2 * self.limit:
                self.points = self.points[::2]
                self.stride *= 2
        self._n += 1


# ---------------------------------------------------------------- compare


@dataclass(slots=True)
class _SignalDiff:
    count: int = 0
    max_abs: float = 0.0
    sum_sq: float = 0.0
    first_divergence: float | None = None


class _Comparer:
    """Recorded command frames against the bridge's latest frame of the same id."""

    def __init__(self, config: BridgeConfig, tolerance: float) -> None:
        self.codec = config.codec
        self.tolerance = tolerance
        self.ids = {o.frame_id | (CAN_EFF_FLAG if config.messages[o.message].is_extended_id else 0)
                    for o in config.outputs.values()}
        self.names = {cid: self.codec.message(cid & _ID_MASK).name for cid in self.ids}
        self.latest: dict[int, bytes] = {}
        self.diffs: dict[str, dict[str, _SignalDiff]] = {}
        self.paired = Counter()
        self.unpaired = Counter()
        self.undecodable = Counter()

    def recorded(self, can_id: int, data: bytes, now: float) -> None:
        name = self.names[can_id]
        ours = self.latest.get(can_id)
        if ours is None:
            self.unpaired[name] += 1
            return
        try:
            theirs = self.codec.decode(can_id & _ID_MASK, data)
        except ValueError:
            self.undecodable[name] += 1
            return
        mine = self.codec.decode(can_id & _ID_MASK, ours)
        self.paired[name] += 1
        per_signal = self.diffs.setdefault(name, {})
        for signal, value in mine.items():
            d = per_signal.get(signal)
            if d is None:
                d = per_signal[signal] = _SignalDiff()
            diff = abs(float(theirs[signal]) - float(value))
            d.count += 1
            d.sum_sq += diff * diff
            if diff > d.max_abs:
                d.max_abs = diff
            if diff > self.tolerance and d.first_divergence is None:
                d.first_divergence = now

    def as_dict(self) -> dict[str, Any]:
        signals = {}
        for name, per_signal in sorted(self.diffs.items()):
            for signal, d in per_signal.items():
                signals[f"{name}.{signal}"] = {
                    "frames": d.count,
                    "max_abs": d.max_abs,
                    "rms": math.sqrt(d.sum_sq / d.count) if d.count else 0.0,
                    "first_divergence": d.first_divergence,
                }
        return {
            "tolerance": self.tolerance,
            "paired": dict(sorted(self.paired.items())),
            "unpaired": dict(sorted(self.unpaired.items())),
            "undecodable": dict(sorted(self.undecodable.items())),
            "signals": signals,
            "diverged": sorted(k for k, v in signals.items() if v["first_divergence"] is not None),
        }


# ---------------------------------------------------------------- the loops


class OutputFiles:
    """The run's output streams in the staging folder, each atomic; all removed on an error."""

    def __init__(self, out_dir: Path, stack: contextlib.ExitStack) -> None:
        self.out_dir = out_dir
        self._stack = stack
        self.names: list[str] = []

    def open(self, name: str) -> IO[str]:
        handle = self._stack.enter_context(atomic_write(self.out_dir / name, newline="\n"))
        self.names.append(name)
        return handle


def _used_ids(config: BridgeConfig, compare: bool) -> set[int]:
    ids = set()
    tx = {o.frame_id for o in config.outputs.values()}
    for message in config.messages.values():
        if message.frame_id in tx and not compare:
            continue
        ids.add(message.frame_id | (CAN_EFF_FLAG if message.is_extended_id else 0))
    return ids


def replay(
    paths: Sequence[str | os.PathLike[str]],
    config: BridgeConfig,
    out_dir: str | os.PathLike[str],
    options: ReplayOptions = ReplayOptions(),
    progress: ProgressFn | None = None,
    frames: Iterable[RawFrame] | None = None,
) -> ReplayResult:
    """Replay the logs ``paths`` (or the raw ``frames`` given instead) through ``config``'s bridge.

    Writes the outputs into ``out_dir`` (created if needed). A KeyboardInterrupt
    during the loop ends it early: what was done is written and the summary is
    marked ``"partial": true`` (the caller decides the exit status).

    :raises LogFormatError: a malformed log line (unless ``skip_bad_lines``); nothing is written.
    :raises OSError: a log cannot be read or an output written.
    """
    target = Path(out_dir)
    ids = None if options.count_all_ids else _used_ids(config, options.compare)
    # The outputs are staged and appear in out_dir together when this block ends normally
    # (an exception leaves out_dir as it was, and creates no empty folder).
    with OutputDir(target, stale=OUTPUT_NAMES) as staged, contextlib.ExitStack() as stack:
        out = staged.path
        batches: Iterator[FrameBatch] | None = None
        if frames is not None:
            source_iter, sources = iter(frames), []
        elif options.decode_only:
            batches, sources = stack.enter_context(open_batch_sources(
                paths, ids, skip_bad_lines=options.skip_bad_lines, max_time_gap=options.max_time_gap,
                channels=options.channels, start=options.start, end=options.end))
        else:
            source_iter, sources = stack.enter_context(
                open_raw_sources(paths, ids, options.skip_bad_lines, options.max_time_gap))
        outputs = OutputFiles(out, stack)
        if options.decode_only:
            loop: _Loop = _DecodeLoop(config, outputs, options)
        else:
            loop = _ReplayLoop(config, outputs, options)
        try:
            if batches is not None:
                loop.run_batches(batches, progress)  # type: ignore[attr-defined]
            else:
                loop.run(_select(source_iter, options), progress, options.progress_every)
        except KeyboardInterrupt:
            loop.partial = True
            log.warning("interrupted after %d frames: writing what is done, summary marked partial",
                        loop.frames)
        loop.finish()
        bad_lines = sum(s.bad_lines for s in sources)
        time_reports = {str(s.path): s.time_report() for s in sources}
        stack.close()  # the two streams are complete: close and rename them inside the staging folder
        summary = loop.summary([str(p) for p in paths], options, bad_lines)
        summary["time"] = {"logs": time_reports, **loop.silences()}
        plot = getattr(loop, "plot", None) if options.report and not options.decode_only else None
        names = finish_outputs(out, summary, outputs.names, plot.points if plot is not None else None, config)
    return ReplayResult(summary, target, loop.partial, [target / name for name in names])


def finish_outputs(out: Path, summary: dict[str, Any], names: list[str],
                   report_points: list[tuple[float, ...]] | None, config: BridgeConfig) -> list[str]:
    """The end of a replay in its staging folder ``out``: ``report.png`` (when ``report_points`` are
    given), then ``summary.json``. Returns the names of every output file."""
    names = list(names)
    if report_points is not None:
        png = write_report(report_points, config, out / "report.png")
        if png is not None:
            names.append("report.png")
    with atomic_write(out / "summary.json", newline="\n") as handle:
        json.dump(summary, handle, indent=2, sort_keys=False, allow_nan=True)
        handle.write("\n")
    names.append("summary.json")
    return names


class _Loop:
    """Shared counters of both loops."""

    partial: bool
    frames: int
    first_time: float | None
    last_time: float | None

    def run(self, frames: Iterator[RawFrame], progress: ProgressFn | None, every: int) -> None:
        raise NotImplementedError

    def finish(self) -> None:
        raise NotImplementedError

    def summary(self, paths: list[str], options: ReplayOptions, bad_lines: int) -> dict[str, Any]:
        raise NotImplementedError

    def silences(self) -> dict[str, Any]:
        """Silences longer than MAX_SILENCE_S whose remaining cycles were skipped (full replay only)."""
        return {"silences_skipped": 0, "first_silence": None}

    def _base_summary(self, mode: str, paths: list[str], options: ReplayOptions, bad_lines: int,
                      per_id: dict[int, int]) -> dict[str, Any]:
        return {
            "mode": mode,
            "partial": self.partial,
            "logs": paths,
            "options": {
                "channels": sorted(options.channels) if options.channels else None,
                "start": options.start,
                "end": options.end,
                "skip_bad_lines": options.skip_bad_lines,
                "count_all_ids": options.count_all_ids,
            },
            "frames": {
                "replayed": self.frames,
                "bad_lines_skipped": bad_lines,
                "per_id": {_hex_id(k): per_id[k] for k in sorted(per_id)},
                "ids_counted": "all" if options.count_all_ids else "configured",
            },
            "log_time": {"first": self.first_time, "last": self.last_time},
        }


class _ReplayLoop(_Loop):
    """The full replay: bridge, cycles in log time, commands.log and per-cycle signals.csv."""

    def __init__(self, config: BridgeConfig, outputs: OutputFiles, options: ReplayOptions) -> None:
        from dbw_bridge.bridge import Bridge

        self.config = config
        self.bridge = Bridge(config)
        self.partial = False
        self.frames = 0
        self.first_time = None
        self.last_time = None
        self.per_id: dict[int, int] = {}
        self.events: list[dict[str, Any]] = []
        self.events_dropped = 0
        self.cycle_time = config.cycle_time
        self.tx_channel = options.tx_channel
        self.comparer = _Comparer(config, options.tolerance) if options.compare else None
        self.plot = Decimator() if options.report else None
        self._signals = outputs.open("signals.csv")
        self._commands = outputs.open("commands.log")
        self._signals.write(",".join(cycle_columns(config)) + "\n")
        self._rows: list[str] = []
        self._lines: list[str] = []
        self._roles = tuple(config.inputs)
        self._events_seen: list[Any] = []  # drained, not yet moved to self.events
        self.silences_skipped = 0
        self.first_silence: tuple[float, float] | None = None  # (last cycle run, next frame) [s]

    def silences(self) -> dict[str, Any]:
        first = None if self.first_silence is None else {"from": self.first_silence[0],
                                                          "to": self.first_silence[1]}
        return {"silences_skipped": self.silences_skipped, "first_silence": first,
                "max_silence_s": MAX_SILENCE_S}

    def run(self, frames: Iterator[RawFrame], progress: ProgressFn | None, every: int) -> None:
        bridge = self.bridge
        on_raw = bridge.on_raw
        step = bridge.step
        per_id = self.per_id
        get_count = per_id.get
        drain = bridge.drain_events
        events = self._events_seen
        rows, lines = self._rows, self._lines
        row_of = cycle_row_maker(self.config, self.bridge)
        comparer = self.comparer
        # the log's frames with the bridge's own transmit ids were sent by the bridge that recorded it:
        # compared (--compare) or only counted, never fed to this bridge (they would be a conflict)
        divert = frozenset(o.frame_id | (CAN_EFF_FLAG if self.config.messages[o.message].is_extended_id else 0)
                           for o in self.config.outputs.values())
        latest = comparer.latest if comparer is not None else None
        plot = self.plot
        period = self.cycle_time
        token = MessageFormatter().token  # the one candump writer's tokens (ids checked and cached)
        tx_channel = ""
        mask = every - 1 if every > 0 and every & (every - 1) == 0 else None
        n = self.frames
        t0 = k = None
        next_t = math.inf
        stamp = ""
        ts = math.nan
        standard_only = not any(cid & CAN_EFF_FLAG for cid in _used_ids(self.config, True))
        silence = MAX_SILENCE_S
        try:
            for ts, channel, cid, data in frames:
                if t0 is None:
                    t0, k, next_t = ts, 0, ts
                    self.first_time = ts
                    if self.tx_channel is None:
                        self.tx_channel = channel or "can0"
                    tx_channel = self.tx_channel
                # the cycles up to this frame; of a long silence only the first `silence` seconds
                horizon = ts if ts - next_t <= silence else next_t + silence
                while True:
                    while next_t <= horizon:
                        sent = step(next_t)
                        new_events = drain()  # every cycle: the bridge keeps only its last 1000
                        if new_events:
                            events.extend(new_events)
                        record = bridge.last_cycle
                        rows.append(row_of(record))
                        if sent:
                            stamp = format_candump_stamp(next_t, tx_channel)
                            for msg in sent:
                                lines.append(stamp + token(msg) + "\n")
                                if latest is not None:
                                    fid = msg.arbitration_id
                                    latest[fid | (CAN_EFF_FLAG if msg.is_extended_id else 0)] = bytes(msg.data)
                        if plot is not None:
                            cmd = record.command
                            plot.add((next_t, record.speed, record.target_speed, cmd.throttle_pct,
                                      cmd.brake_pct, float(record.state), float(record.faults)))
                        k += 1
                        next_t = round(t0 + k * period, 6)
                        if len(rows) >= _FLUSH_ROWS:
                            self._flush()
                    if horizon == ts:
                        break
                    # a silence longer than `silence`: skip to the grid's last cycle at or before ts
                    self.silences_skipped += 1
                    if self.first_silence is None:
                        self.first_silence = (round(t0 + (k - 1) * period, 6), ts)
                    k = max(k, math.floor((ts - t0) / period))
                    next_t = round(t0 + k * period, 6)
                    while next_t > ts:
                        k -= 1
                        next_t = round(t0 + k * period, 6)
                    horizon = ts
                n += 1
                per_id[cid] = get_count(cid, 0) + 1
                if cid in divert:
                    if comparer is not None:
                        comparer.recorded(cid, data, ts)
                elif standard_only:
                    on_raw(cid, data, ts)
                else:
                    on_raw(cid & _ID_MASK, data, ts, cid > _ID_MASK)
                if mask is not None and n & mask == 0 and progress is not None:
                    self.frames = n
                    progress(n, ts)
        finally:
            self.frames = n
            self.last_time = None if t0 is None else ts
            if progress is not None:
                progress(n, ts)

    def _flush(self) -> None:
        self._signals.write("".join(self._rows))
        self._rows.clear()
        self._commands.write("".join(self._lines))
        self._lines.clear()
        self._drain()

    def _drain(self) -> None:
        self._events_seen.extend(self.bridge.drain_events())
        for event in self._events_seen:
            if len(self.events) < MAX_EVENTS:
                self.events.append({"time": event.time, "kind": event.kind, "detail": event.detail})
            else:
                self.events_dropped += 1
        self._events_seen.clear()

    def finish(self) -> None:
        self._flush()

    def summary(self, paths: list[str], options: ReplayOptions, bad_lines: int) -> dict[str, Any]:
        stats = self.bridge.stats
        rejected: dict[str, dict[str, int]] = {}
        for (message, reason), count in sorted(stats.rejected.items()):
            rejected.setdefault(message, {})[reason] = count
        result = self._base_summary("replay", paths, options, bad_lines, self.per_id)
        result.update({
            "cycle_time": self.cycle_time,
            "cycles": stats.cycles,
            "tx_channel": self.tx_channel,
            "e2e_rejections": rejected,
            "accepted": dict(sorted(stats.accepted.items())),
            "timeouts": dict(sorted(stats.timeouts.items())),
            "final_state": self.bridge.state.name,
            "transitions": [e for e in self.events if e["kind"] == "transition"],
            "events": self.events,
            "events_dropped": self.events_dropped,
            "bridge": stats.as_dict(),
        })
        if self.comparer is not None:
            result["compare"] = self.comparer.as_dict()
        return result


def cycle_row_maker(config: BridgeConfig, bridge: Bridge, time_offset: float = 0.0) -> Callable[[CycleRecord], str]:
    """The per-cycle ``signals.csv`` row of ``bridge``'s :class:`CycleRecord` (see :func:`cycle_columns`).

    One ``%``-format per row, floats as ``%.9g`` (precomputed: formatting is the cost). ``time_offset``
    [s] is added to the cycle's time (a recording's core time -> its log time).
    """
    values = bridge.last_values
    roles = tuple(config.inputs)
    if len(roles) > 1:
        all_roles = itemgetter(*roles)
    elif roles:
        all_roles = lambda v: (v[roles[0]],)  # noqa: E731
    else:
        all_roles = lambda v: ()  # noqa: E731
    role_fmts = [(r, _role_format(config.inputs[r])) for r in roles]
    role_fmt = ",".join(f for _, f in role_fmts)
    debug_fields, debug_formats = _debug_layout()
    debug_of = attrgetter(*debug_fields)
    debug_fmt = ",".join(debug_formats)
    no_debug = "," * (len(debug_fields) - 1)
    head_fmt = "%.6f,%s,%s,"
    body_fmt = ",%.9g,%s,%.9g,%.9g,%.9g,%.9g,%.9g,%d,%.9g,"
    if not roles:
        body_fmt = body_fmt[1:]  # no role columns between the head and the body
    full_fmt = head_fmt + role_fmt + body_fmt + debug_fmt + "\n"
    bare_fmt = head_fmt + role_fmt + body_fmt + no_debug + "\n"
    fault_cache: dict[int, str] = {}
    state_names = {state: state.name for state in DbwState}
    n_roles = len(roles)

    def row(record: CycleRecord) -> str:
        cmd = record.command
        head = (record.time + time_offset, state_names[record.state], _fault_text(int(record.faults), fault_cache))
        tail = (record.speed, record.gear, record.pitch, record.target_speed, record.target_accel,
                cmd.throttle_pct, cmd.brake_pct, cmd.enable, cmd.accel_cmd)
        if len(values) < n_roles:  # some role not received yet: the slow, general path
            inputs = ",".join([fmt % values[r] if r in values else "" for r, fmt in role_fmts])
            debug = no_debug if record.debug is None else debug_fmt % debug_of(record.debug)
            return ("%.6f,%s,%s," % head) + inputs + (body_fmt % tail) + debug + "\n"
        debug = record.debug
        if debug is None:
            return bare_fmt % (head + all_roles(values) + tail)
        return full_fmt % (head + all_roles(values) + tail + debug_of(debug))

    return row


class _DecodeLoop(_Loop):
    """Decode only: the receive path's batch form (:mod:`dbw_bridge.decode`) over every frame of a
    configured message, one row each in ``signals.csv``."""

    def __init__(self, config: BridgeConfig, outputs: OutputFiles, options: ReplayOptions) -> None:
        self.config = config
        self.partial = False
        self.frames = 0
        self.first_time = None
        self.last_time = None
        self._receive = receive_batch(build_rx_messages(config))
        self._table = role_table(decode_columns(config)[4:])
        self._signals = outputs.open("signals.csv")
        self._signals.write(self._table.header)

    def run_batches(self, batches: Iterator[FrameBatch], progress: ProgressFn | None) -> None:
        """The loop over whole batches of frames (see :func:`batch_frames`)."""
        n = 0
        ts = math.nan
        receive, table, signals = self._receive, self._table, self._signals
        try:
            for batch in batches:
                if not len(batch):
                    continue
                if self.first_time is None:
                    self.first_time = float(batch.timestamps[0])
                signals.write(table.text(batch, receive(batch)))
                n += len(batch)
                ts = float(batch.timestamps[-1])
                self.frames = n
                if progress is not None:
                    progress(n, ts)
        finally:
            self.frames = n
            self.last_time = ts if n else None

    def run(self, frames: Iterator[RawFrame], progress: ProgressFn | None, every: int) -> None:
        self.run_batches(raw_batches(enumerate(frames, 1), max(every, 1 << 12)), progress)

    def finish(self) -> None:
        pass

    def summary(self, paths: list[str], options: ReplayOptions, bad_lines: int) -> dict[str, Any]:
        counts = self._receive.counts()
        order = {name: code for code, name in enumerate(STATUS_NAMES)}
        e2e = {message: dict(sorted(c.items(), key=lambda kv: order[kv[0]])) for message, c in sorted(counts.items())}
        rejected = {message: {k: v for k, v in c.items() if k not in _ACCEPTED} for message, c in e2e.items()}
        result = self._base_summary("decode-only", paths, options, bad_lines, self._receive.frames_per_id())
        result.update({"e2e": e2e, "e2e_rejections": {m: c for m, c in rejected.items() if c}})
        return result


_ACCEPTED = ("OK", "NOT_PROTECTED")


# ---------------------------------------------------------------- report.png


def write_report(points: list[tuple[float, ...]], config: BridgeConfig, path: Path) -> Path | None:
    """Speed and target, pedals, state and faults over log time; None if matplotlib is missing.

    ``points``: ``(time, speed, target_speed, throttle_pct, brake_pct, state, faults)`` per cycle
    (a :class:`Decimator`'s).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.info("matplotlib is not installed (the 'report' extra): no report.png")
        return None
    if not points:
        log.info("no cycles: no report.png")
        return None
    t0 = points[0][0]
    t = [p[0] - t0 for p in points]
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(11, 10), constrained_layout=True,
                             gridspec_kw={"height_ratios": [3, 3, 1.5, 2.5]})
    axes[0].plot(t, [p[1] for p in points], label="speed (measured)", lw=1)
    if "target_speed" in config.inputs:
        axes[0].plot(t, [p[2] for p in points], label="target speed", lw=1, ls="--")
    axes[0].set_ylabel("speed [m/s]")
    axes[0].legend(loc="upper right")
    axes[1].plot(t, [p[3] for p in points], label="throttle", lw=1, color="tab:green")
    axes[1].plot(t, [p[4] for p in points], label="brake", lw=1, color="tab:red")
    axes[1].set_ylabel("pedal command [%]")
    axes[1].legend(loc="upper right")
    axes[2].step(t, [p[5] for p in points], where="post", lw=1.2)
    axes[2].set_yticks(range(5), ["OFF", "READY", "ENGAGED", "SAFE_STOP", "FAULT"])
    axes[2].set_ylim(-0.5, 4.5)
    axes[2].set_ylabel("state")
    flags = [f for f in Fault if f.name]
    for row, flag in enumerate(flags):
        on = [ti for ti, p in zip(t, points) if int(p[6]) & flag]
        if on:
            axes[3].plot(on, [row] * len(on), "|", ms=6, color="tab:orange")
    axes[3].set_yticks(range(len(flags)), [f.name for f in flags], fontsize=7)
    axes[3].set_ylim(-0.5, len(flags) - 0.5)
    axes[3].set_ylabel("fault flags")
    axes[3].grid(axis="y", lw=0.3)
    axes[3].set_xlabel(f"log time - {t0:.6f} [s]")
    fig.suptitle("dbw-bridge replay")
    try:
        with atomic_write(path, mode="wb") as handle:
            fig.savefig(handle, format="png", dpi=100, metadata={"Software": None})
    finally:
        plt.close(fig)
    return path


# ---------------------------------------------------------------- onto a bus


@dataclass(slots=True)
class PlayResult:
    """What :func:`play_to_bus` sent."""

    sent: int = 0
    skipped: int = 0
    errors: int = 0
    max_lateness: float = 0.0  # [s] worst send time after its deadline
    partial: bool = False


def play_to_bus(
    frames: Iterable[Frame],
    bus: can.BusABC,
    clock: Clock | None = None,
    rate: float = 1.0,
    only_ids: set[int] | None = None,
    exclude_ids: set[int] | None = None,
) -> PlayResult:
    """Send ``frames`` onto ``bus`` at their log times scaled by 1/``rate``, like canplayer.

    Frame ``i`` is sent at ``start + (t_i - t_0) / rate`` on ``clock`` (absolute
    deadlines: a late send does not delay the ones after it). Error frames are
    skipped; ids are filtered by ``only_ids``/``exclude_ids`` (29-bit ids with
    CAN_EFF_FLAG). A send that raises :class:`can.CanError` is counted and logged.
    Ctrl-C stops early and returns with ``partial`` set.

    :raises ValueError: ``rate`` is not a finite number > 0.
    """
    import can

    check_number(rate, "rate", above=0.0)
    clock = clock or MonotonicClock()
    result = PlayResult()
    start = log_start = None
    try:
        for frame in frames:
            can_id = frame.arbitration_id | CAN_EFF_FLAG if frame.is_extended_id else frame.arbitration_id
            if frame.is_error or (only_ids is not None and can_id not in only_ids) or (
                    exclude_ids is not None and can_id in exclude_ids):
                result.skipped += 1
                continue
            if start is None:
                start, log_start = clock.monotonic(), frame.timestamp
            deadline = start + (frame.timestamp - log_start) / rate  # type: ignore[operator]
            clock.sleep_until(deadline)
            lateness = clock.monotonic() - deadline
            if lateness > result.max_lateness:
                result.max_lateness = lateness
            try:
                bus.send(frame.to_message())
                result.sent += 1
            except can.CanError as error:
                result.errors += 1
                if result.errors <= 5 or result.errors % 1000 == 0:
                    log.warning("send of 0x%X failed (%d so far): %s", frame.arbitration_id, result.errors, error)
    except KeyboardInterrupt:
        result.partial = True
    return result
