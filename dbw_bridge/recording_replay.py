"""Replay of a flight recording: the recorded calls through this build's core, compared byte for byte.

``dbw-bridge replay DIR`` on a folder written by ``dbw-bridge run --record``
(:mod:`dbw_bridge.recording` describes the files). Each run of the recording
(one daemon from start to stop) gets a fresh :class:`~dbw_bridge.bridge.Bridge`
and its segments in order; each recorded call is made again with exactly the
recorded arguments: ``on_frame(msg, t)`` per frame, ``step(t)`` on the
recorded ticks, ``on_bus_error``/``on_bus_ok``, ``shutdown_frames``. What
``step`` and ``shutdown_frames`` return now is compared with what they
returned in the car, frame by frame, byte for byte: same build and config,
same frames; another build, and the comparison says where it would have sent
something else.

A plain log replay (:mod:`dbw_bridge.replay`) runs the core on a grid of
its own; this one runs it on the daemon's own cycle times, in the daemon's own
call order, which is what makes the result exact.

Outputs in ``out_dir`` (each atomic; ``summary.json`` last):

- ``commands.log``: this build's frames, candump ``-L``, stamped with the cycle's log time;
- ``sent.log``: the recorded frames ``bus.send`` accepted (what the car got);
- ``signals.csv``: one row per cycle, the columns of :func:`~dbw_bridge.replay.cycle_columns`
  (``time`` is log time: the recording's candump scale);
- ``differences.csv`` with ``compare``: every frame that differs, with the signals that differ;
- ``summary.json``, and ``report.png`` with ``report``.

A run ends at its last recorded call. The frames a crash left in its last
log past the sidecar's end (the log is written first) are counted
(``frames.after_last_record``) and named in a caveat, not fed: no record
says what the core did between them (docs/daemon.md, "Replaying a crashed
segment").

``start``/``end`` [log time, s] limit ``commands.log``, ``sent.log``,
``signals.csv`` and the report to a window; the core still gets every call
before it (its state depends on all of them), and the comparison covers the
whole recording.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from dbw_bridge.bridge import Bridge
from dbw_bridge.canlog import Frame, format_candump_stamp, format_frame_token, parse_frame_token
from dbw_bridge.config import BridgeConfig
from dbw_bridge.recording import (
    BUS_ERROR,
    BUS_OK,
    FRAME,
    GAP,
    NOT_SENT,
    SHUTDOWN,
    STEP,
    Recording,
    Run,
    SegmentReader,
    to_us,
)
from dbw_bridge.fileio import OutputDir
from dbw_bridge.replay import (
    MAX_EVENTS,
    OUTPUT_NAMES,
    Decimator,
    OutputFiles,
    ReplayResult,
    cycle_columns,
    cycle_row_maker,
    finish_outputs,
)

log = logging.getLogger(__name__)

__all__ = ["RecordingReplayOptions", "config_mismatches", "replay_recording"]

#: Differences kept in summary.json (``differences.csv`` has them all).
MAX_LISTED = 100
_FLUSH = 4096

ProgressFn = Callable[[int, float], None]


@dataclass(frozen=True, slots=True)
class RecordingReplayOptions:
    """How to replay a recording. ``start``/``end``: the output window in log time [s] (inclusive)."""

    compare: bool = False  # also write differences.csv and the per-signal table
    start: float | None = None
    end: float | None = None
    report: bool = False
    progress_every: int = 1 << 16  # frames


@dataclass(slots=True)
class _SignalDiff:
    frames: int = 0
    max_abs: float = 0.0
    first: float | None = None


@dataclass(slots=True)
class _Comparison:
    """The recorded outputs against this build's, frame by frame."""

    codec: Any
    frames: int = 0
    different: int = 0
    cycles_different: int = 0
    first: dict[str, Any] | None = None
    listed: list[dict[str, Any]] = field(default_factory=list)
    signals: dict[str, _SignalDiff] = field(default_factory=dict)
    per_message: Counter = field(default_factory=Counter)

    def check(self, when: float, run: int, cycle: int, kind: str, recorded: list[str], replayed: list[str],
              rows: list[str] | None) -> None:
        """Compare one call's frames; the pairs are by frame id in order (each id once per call, normally)."""
        self.frames += max(len(recorded), len(replayed))
        if recorded == replayed:
            return
        self.cycles_different += 1
        pairs: dict[str, list[list[str]]] = {}
        for side, frames in enumerate((recorded, replayed)):
            for token in frames:
                slots = pairs.setdefault(token.split("#", 1)[0], [])
                index = sum(1 for slot in slots if slot[side])
                if index == len(slots):
                    slots.append(["", ""])
                slots[index][side] = token
        found = False
        for slots in pairs.values():
            for old, new in slots:
                if old != new:
                    found = True
                    self._add(when, run, cycle, kind, old, new, rows)
        if not found:  # the same frames in another order
            self._add(when, run, cycle, kind, " ".join(recorded), " ".join(replayed), rows, order=True)

    def _add(self, when: float, run: int, cycle: int, kind: str, old: str, new: str, rows: list[str] | None,
             order: bool = False) -> None:
        self.different += 1
        message, signals = ("(order)", {}) if order else self._signals(old, new, when)
        self.per_message[message] += 1
        entry = {"time": when, "run": run, "cycle": cycle, "call": kind, "message": message,
                 "recorded": old, "replayed": new, "signals": signals}
        if self.first is None:
            self.first = entry
        if len(self.listed) < MAX_LISTED:
            self.listed.append(entry)
        if rows is not None:
            text = "; ".join(f"{name} {a!r}->{b!r}" for name, (a, b) in signals.items())
            rows.append(f"{when:.6f},{run},{cycle},{kind},{message},{old},{new},\"{text}\"\n")

    def _signals(self, old: str, new: str, when: float) -> tuple[str, dict[str, tuple[Any, Any]]]:
        """The message name and ``{signal: (recorded, replayed)}`` of the signals that differ."""
        frames = [parse_frame_token(t) if t else None for t in (old, new)]
        ids = {f.arbitration_id for f in frames if f is not None}
        name = "/".join(sorted(self._name(i) for i in ids)) or "?"
        if len(ids) != 1 or None in frames:
            return name, {}
        try:
            a, b = (self.codec.decode(f.arbitration_id, f.data) for f in frames)  # type: ignore[union-attr]
        except ValueError:
            return name, {}
        changed = {}
        for signal, value in b.items():
            if a.get(signal) != value:
                changed[signal] = (a.get(signal), value)
                d = self.signals.setdefault(f"{name}.{signal}", _SignalDiff())
                d.frames += 1
                with contextlib.suppress(TypeError, ValueError):
                    d.max_abs = max(d.max_abs, abs(float(value) - float(a.get(signal, math.nan))))
                if d.first is None:
                    d.first = when
        return name, changed

    def _name(self, frame_id: int) -> str:
        try:
            return self.codec.message(frame_id).name
        except (KeyError, ValueError):
            return f"0x{frame_id:X}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "identical": self.different == 0,
            "frames": self.frames,
            "frames_different": self.different,
            "cycles_different": self.cycles_different,
            "per_message": dict(sorted(self.per_message.items())),
            "first_difference": self.first,
            "signals": {k: {"frames": d.frames, "max_abs": d.max_abs, "first_divergence": d.first}
                        for k, d in sorted(self.signals.items())},
            "listed": self.listed,
        }


def _digest(path: Path | None) -> str | None:
    if path is None:
        return None
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def config_mismatches(header: dict[str, Any], config: BridgeConfig) -> list[str]:
    """Which of config, DBC and calibration differ (by sha256) from the files the recording was made with."""
    mine = {"config": _digest(Path(config.source)) if Path(config.source).is_file() else None,
            "dbc": _digest(config.dbc_path), "calibration": _digest(config.calibration_path)}
    differ = []
    for key, digest in mine.items():
        theirs = (header.get(key) or {}).get("sha256") if isinstance(header.get(key), dict) else None
        if theirs != digest:
            differ.append(key)
    return differ


class _Writer:
    """One candump output: lines buffered and written in chunks."""

    def __init__(self, handle: IO[str]) -> None:
        self.handle = handle
        self.lines: list[str] = []

    def add(self, line: str) -> None:
        self.lines.append(line)
        if len(self.lines) >= _FLUSH:
            self.flush()

    def flush(self) -> None:
        self.handle.write("".join(self.lines))
        self.lines.clear()


def replay_recording(
    directory: str | os.PathLike[str],
    config: BridgeConfig,
    out_dir: str | os.PathLike[str],
    options: RecordingReplayOptions = RecordingReplayOptions(),
    progress: ProgressFn | None = None,
) -> ReplayResult:
    """Replay the recording in ``directory`` through ``config``'s bridge; outputs into ``out_dir``.

    ``summary["comparison"]["identical"]`` says whether every frame matched.
    A KeyboardInterrupt ends it early (outputs written, ``partial`` set).

    :raises LogFormatError: a malformed segment (nothing is written).
    :raises ValueError: ``directory`` holds no segment with a sidecar.
    """
    recording = Recording(Path(directory))
    if not recording.runs:
        raise ValueError(f"{directory}: no recording segments (*.calls) in this folder")
    target = Path(out_dir)
    start = -math.inf if options.start is None else options.start
    end = math.inf if options.end is None else options.end
    comparison = _Comparison(config.codec)
    plot = Decimator() if options.report else None
    runs: list[dict[str, Any]] = []
    events: list[dict[str, Any]] = []
    events_dropped = 0
    totals: dict[str, Any] = {"cycles": 0, "frames": 0, "frame_errors": 0, "after_last_record": 0, "gaps": 0,
                              "gap_cycles": 0}
    partial = False
    bridges: list[Bridge] = []
    first_time = last_time = None
    # staged, and moved into out_dir together when the block ends normally (fileio.OutputDir)
    with OutputDir(target, stale=OUTPUT_NAMES) as staged, contextlib.ExitStack() as stack:
        out = staged.path
        outputs = OutputFiles(out, stack)
        signals = _Writer(outputs.open("signals.csv"))
        signals.add(",".join(cycle_columns(config)) + "\n")
        commands = _Writer(outputs.open("commands.log"))
        sent_log = _Writer(outputs.open("sent.log"))
        diffs = None
        if options.compare:
            diffs = _Writer(outputs.open("differences.csv"))
            diffs.add("time,run,cycle,call,message,recorded,replayed,signals\n")
        try:
            for number, run in enumerate(recording.runs):
                bridge = Bridge(config)
                bridges.append(bridge)
                info = _run_info(run, config)
                runs.append(info)
                on_frame, step, drain = bridge.on_frame, bridge.step, bridge.drain_events
                produced: list = []  # what the last step or shutdown_frames returned (not_sent refers to it)
                cycle = 0
                for segment, header in zip(run.segments, run.headers):
                    offset_us = int(header["wall_offset_us"])
                    offset = offset_us / 1e6
                    channel = str(header.get("channel") or "can0")
                    row = cycle_row_maker(config, bridge, time_offset=offset)
                    last = segment is run.segments[-1]
                    reader = SegmentReader(segment, tail=not last)  # a run ends at its last record
                    for call in reader:
                        kind = call[0]
                        if kind is FRAME:
                            _, t, msg, args, kwargs = call
                            totals["frames"] += 1
                            try:
                                on_frame(msg, t, *args, **kwargs)
                            except Exception as error:  # as the daemon does: count it, go on
                                totals["frame_errors"] += 1
                                log.debug("on_frame raised on a recorded frame: %s", error)
                            if progress is not None and totals["frames"] % options.progress_every == 0:
                                progress(totals["frames"], (to_us(t) + offset_us) / 1e6)
                            continue
                        if kind is STEP or kind is SHUTDOWN:
                            _, t, recorded, sent = call
                            produced = step(t) if kind is STEP else bridge.shutdown_frames(t)
                            when = (to_us(t) + offset_us) / 1e6
                            first_time = when if first_time is None else first_time
                            last_time = when
                            replayed = [format_frame_token(Frame.from_message(m)) for m in produced]
                            comparison.check(when, number, cycle, kind, recorded, replayed,
                                             diffs.lines if diffs is not None else None)
                            if kind is STEP:
                                cycle += 1
                                totals["cycles"] += 1
                            new_events = drain()
                            for event in new_events:
                                if len(events) < MAX_EVENTS:
                                    events.append({"time": event.time + offset, "run": number, "kind": event.kind,
                                                   "detail": event.detail})
                                else:
                                    events_dropped += 1
                            if start <= when <= end:
                                stamp = format_candump_stamp(when, channel)
                                for token in replayed:
                                    commands.add(stamp + token + "\n")
                                for token in recorded[:sent]:
                                    sent_log.add(stamp + token + "\n")
                                if kind is STEP:
                                    record = bridge.last_cycle
                                    signals.add(row(record))
                                    if plot is not None:
                                        cmd = record.command
                                        plot.add((when, record.speed, record.target_speed, cmd.throttle_pct,
                                                  cmd.brake_pct, float(record.state), float(record.faults)))
                            if diffs is not None and len(diffs.lines) >= _FLUSH:
                                diffs.flush()
                        elif kind is NOT_SENT:
                            positions = call[2]
                            bridge.not_sent([produced[i] for i in positions if 0 <= i < len(produced)])
                        elif kind is BUS_ERROR:
                            bridge.on_bus_error(call[1])
                        elif kind is BUS_OK:
                            bridge.on_bus_ok(call[1])
                        elif kind is GAP:
                            totals["gaps"] += 1
                            totals["gap_cycles"] += call[1]
                            info["gaps"].append({"segment": segment.stem, "cycles": call[1], "after_cycle": cycle})
                    if reader.torn:
                        info["torn"].append(segment.stem)
                    if reader.trailer is not None and reader.trailer.get("closed") == "recovered":
                        info["recovered_segments"].append(segment.stem)
                    if last and reader.tail_frames:
                        info["frames_after_last_record"] = reader.tail_frames
                        totals["after_last_record"] += reader.tail_frames
                    if reader.trailer is not None and reader.trailer.get("exact_times") is False:
                        info["inexact_times"].append(segment.stem)
                info["cycles"] = cycle
        except KeyboardInterrupt:
            partial = True
            log.warning("interrupted after %d frames: writing what is done, summary marked partial", totals["frames"])
        for writer in (signals, commands, sent_log, diffs):
            if writer is not None:
                writer.flush()
        stack.close()  # the streams are complete: closed and renamed inside the staging folder
        summary = _summary(recording, runs, totals, comparison, bridges, events, events_dropped, partial, options,
                           first_time, last_time)
        names = finish_outputs(out, summary, outputs.names, plot.points if plot is not None else None, config)
    return ReplayResult(summary, target, partial, [target / name for name in names])


def _run_info(run: Run, config: BridgeConfig) -> dict[str, Any]:
    first = run.headers[0]
    return {
        "run": run.run,
        "segments": [s.stem for s in run.segments],
        "open_segments": [s.stem for s in run.segments if s.is_open],
        "recovered_segments": [],  # closed by a later start after a crash (trailer "closed": "recovered")
        "starts_mid_run": run.starts_mid_run,
        "missing_segments": run.missing,
        "start_utc": first.get("start_utc"),
        "build": first.get("build"),
        "config_differs": config_mismatches(first, config),
        "cycles": 0,
        "gaps": [],
        "torn": [],
        "inexact_times": [],
        "frames_after_last_record": 0,  # in the last segment's log past its sidecar's end: counted, not fed
    }


def _summary(recording: Recording, runs: list[dict[str, Any]], totals: dict[str, Any], comparison: _Comparison,
             bridges: list[Bridge], events: list[dict[str, Any]], events_dropped: int, partial: bool,
             options: RecordingReplayOptions, first: float | None, last: float | None) -> dict[str, Any]:
    rejected: dict[str, dict[str, int]] = {}
    accepted: Counter = Counter()
    timeouts: Counter = Counter()
    for bridge in bridges:
        for (message, reason), count in sorted(bridge.stats.rejected.items()):
            rejected.setdefault(message, {})
            rejected[message][reason] = rejected[message].get(reason, 0) + count
        accepted.update(bridge.stats.accepted)
        timeouts.update(bridge.stats.timeouts)
    caveats = []
    for run in runs:
        if run["starts_mid_run"]:
            caveats.append(f"run {run['run']}: its first segments are missing; the core started mid-run, so "
                           "the comparison cannot be exact")
        if run["missing_segments"]:
            caveats.append(f"run {run['run']}: segments {run['missing_segments']} are missing")
        if run["gaps"]:
            caveats.append(f"run {run['run']}: {sum(g['cycles'] for g in run['gaps'])} cycles were not recorded "
                           "(queue full); differences after a gap may come from the lost calls")
        for stem in run["recovered_segments"]:
            caveats.append(f"run {run['run']}: {stem} was left open by a crash (kill -9, power cut) and closed by "
                           "the next start (trailer 'recovered'): the run ends at its last recorded call")
        if run["frames_after_last_record"]:
            caveats.append(f"run {run['run']}: the last {run['frames_after_last_record']} frames of "
                           f"{run['segments'][-1]}'s log have no record in its sidecar (the log is written first, "
                           "and the sidecar lines of their cycles never came: a crash, or a segment still being "
                           "written); the core was not given them and no command is compared for them")
        cut = [stem for stem in run["torn"] if stem not in run["open_segments"]]
        if cut:
            caveats.append(f"run {run['run']}: {', '.join(cut)} ended early (a crash); the run ends there")
        if run["inexact_times"]:
            caveats.append(f"run {run['run']}: core times off the 1 us grid in {run['inexact_times']}")
        if run["config_differs"]:
            caveats.append(f"run {run['run']}: recorded with another {', '.join(run['config_differs'])} "
                           "(by sha256) than the one replayed")
    return {
        "mode": "recording",
        "partial": partial,
        "recording": str(recording.directory),
        "orphan_logs": [s.stem for s in recording.orphans],
        "runs": runs,
        "cycles": totals["cycles"],
        "frames": {"fed": totals["frames"], "frame_errors": totals["frame_errors"],
                   "after_last_record": totals["after_last_record"]},
        "gaps": {"count": totals["gaps"], "cycles": totals["gap_cycles"]},
        "log_time": {"first": first, "last": last},
        "window": {"start": options.start, "end": options.end},
        "comparison": comparison.as_dict(),
        "caveats": caveats,
        "e2e_rejections": rejected,
        "accepted": dict(sorted(accepted.items())),
        "timeouts": dict(sorted(timeouts.items())),
        "final_state": bridges[-1].state.name if bridges else None,
        "transitions": [e for e in events if e["kind"] == "transition"],
        "events": events,
        "events_dropped": events_dropped,
    }
