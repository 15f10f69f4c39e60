"""The flight recorder's files: names, the sidecar's lines, and reading a recording back.

``dbw-bridge run --record DIR`` writes them (:mod:`dbw_bridge.runtime.recorder`),
``dbw-bridge replay DIR`` reads them (:mod:`dbw_bridge.recording_replay`);
docs/daemon.md, "Recording", is the user's description.

A recording is a folder of *segments*, in the order of their sequence number.
A segment is two files with one stem, ``dbw-<UTC start>-<seq>``:

- ``<stem>.log``: candump ``-L``, every frame the daemon gave the core
  (``Bridge.on_frame``), in the order it gave them, stamped with the time the
  core was given on the wall-clock scale: the core's (monotonic) time plus the
  segment's ``wall_offset_us``. Nothing but received bus traffic, so
  canplayer, python-can and ``dbw-bridge replay LOG`` read it as a plain log.
- ``<stem>.calls``: the *sidecar*, one line per other call into the core, in
  order, each saying how many more of the log's frames were fed before it:

  ==================================  =============================================================
  ``H {json}``                        header, the first line: format, run, offsets, build, config
  ``S <t> <n> <sent> <token>...``     ``n`` more frames, then ``step(t)``; it returned the tokens,
                                      and ``bus.send`` accepted the first ``sent`` of them
  ``X <t> <n> <sent> <token>...``     ``n`` more frames, then ``shutdown_frames(t)``
  ``E <t> <n>`` / ``K <t> <n>``       ``n`` more frames, then ``on_bus_error(t)`` / ``on_bus_ok(t)``
  ``N <t> <n> <i>...``                ``n`` more frames, then ``not_sent(frames)``: the frames the last
                                      ``step`` returned at positions ``i`` (``t``: that step's time)
  ``F <n> {json}``                    ``n`` more frames, then one more that was fed with extra
                                      arguments or attributes (``args``, ``kwargs``, ``is_rx``)
  ``D <cycles>``                      a gap: this many cycles' calls were not recorded (queue full)
  ``C {json}``                        trailer, the last line of a closed segment
  ==================================  =============================================================

  ``t`` is the core's time in integer microseconds: the daemon's clock reads
  on a 1 us grid (:mod:`dbw_bridge.clock`), so ``t / 1e6`` is exactly
  the float the core was given, and so is a log line's stamp minus the
  offset. Tokens are candump's ``<id>#<data>``. Frames after the sidecar's
  last line were fed too (a crash cut the sidecar short).

Why a sidecar and not a second channel name in the log: canplayer puts every
line of a log on the bus whose name it carries (or fails on a name no
interface has), and python-can users would take the lines for bus traffic.
The ticks, the sent frames and the bus events are not bus traffic.

An open segment is ``<stem>.open.log`` + ``<stem>.open.calls``; closing
renames both, so a name without ``.open`` is a whole, fsynced segment. A
closed segment may be gzipped (``.log.gz``, ``.calls.gz``).
"""

from __future__ import annotations

import gzip
import json
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from datetime import datetime, timezone
from itertools import islice
from pathlib import Path
from typing import IO, Any

import can

from dbw_bridge.canlog import CandumpReader, Frame, parse_candump_line, parse_frame_token
from dbw_bridge.errors import LogFormatError

__all__ = [
    "BUS_ERROR",
    "BUS_OK",
    "FORMAT",
    "FRAME",
    "GAP",
    "NOT_SENT",
    "SHUTDOWN",
    "STEP",
    "Recording",
    "Run",
    "Segment",
    "SegmentReader",
    "from_us",
    "is_recording",
    "list_segments",
    "on_grid",
    "segment_stem",
    "to_us",
]

FORMAT = "dbw-bridge recording"
VERSION = 1

# call kinds, as the reader yields them (and the sidecar's letters)
FRAME = "frame"
STEP = "step"
SHUTDOWN = "shutdown"
BUS_ERROR = "bus_error"
BUS_OK = "bus_ok"
NOT_SENT = "not_sent"
GAP = "gap"
LETTERS = {STEP: "S", SHUTDOWN: "X", BUS_ERROR: "E", BUS_OK: "K", NOT_SENT: "N"}
_KINDS = {letter: kind for kind, letter in LETTERS.items()}

_NAME = re.compile(r"^dbw-(\d{8}T\d{6}Z)-(\d{6,})\.(open\.)?(log|calls)(\.gz)?$")
#: Temporary files of a compression in progress (removed at start if a crash left one).
PART_SUFFIX = ".part"


def to_us(t: float) -> int:
    """Seconds -> integer microseconds (exact for a reading on the 1 us grid)."""
    return round(t * 1e6)


def from_us(us: int) -> float:
    """Integer microseconds -> the float seconds on the 1 us grid (``us / 1e6``, correctly rounded)."""
    return us / 1e6


def on_grid(t: float) -> bool:
    """Whether ``t`` is a 1 us grid value, i.e. a recording stores it exactly."""
    return from_us(to_us(t)) == t


def segment_stem(wall_us: int, seq: int) -> str:
    """``dbw-YYYYmmddTHHMMSSZ-NNNNNN``: the segment's start (UTC, whole seconds) and sequence number."""
    start = datetime.fromtimestamp(wall_us // 1_000_000, tz=timezone.utc)
    return f"dbw-{start:%Y%m%dT%H%M%SZ}-{seq:06d}"


def utc_text(wall_us: int) -> str:
    """ISO 8601 UTC with microseconds, for headers and summaries."""
    whole = datetime.fromtimestamp(wall_us // 1_000_000, tz=timezone.utc)
    return f"{whole:%Y-%m-%dT%H:%M:%S}.{wall_us % 1_000_000:06d}Z"


# ---------------------------------------------------------------- sidecar lines (the writer's side)


def header_line(header: dict[str, Any]) -> str:
    return "H " + json.dumps({"format": FORMAT, "version": VERSION, **header}, sort_keys=True) + "\n"


def trailer_line(trailer: dict[str, Any]) -> str:
    return "C " + json.dumps(trailer, sort_keys=True) + "\n"


def frames_line(letter: str, t_us: int, fed: int, sent: int, tokens: list[str]) -> str:
    """An ``S`` (step) or ``X`` (shutdown) line."""
    return f"{letter} {t_us} {fed} {sent} {' '.join(tokens)}\n" if tokens else f"{letter} {t_us} {fed} {sent}\n"


def event_line(letter: str, t_us: int, fed: int) -> str:
    """An ``E`` (bus error) or ``K`` (bus ok) line."""
    return f"{letter} {t_us} {fed}\n"


def not_sent_line(t_us: int, fed: int, positions: list[int]) -> str:
    """An ``N`` line: ``not_sent`` of the last output's frames at ``positions``."""
    return f"N {t_us} {fed} {' '.join(map(str, positions))}\n" if positions else f"N {t_us} {fed}\n"


def extras_line(fed: int, extras: dict[str, Any]) -> str:
    """An ``F`` line; a value JSON cannot hold is written as its ``repr`` (never an error on the writer)."""
    return f"F {fed} {json.dumps(extras, sort_keys=True, default=repr)}\n"


def gap_line(cycles: int) -> str:
    return f"D {cycles}\n"


# ---------------------------------------------------------------- the folder


@dataclass(frozen=True, slots=True)
class Segment:
    """One segment's files in a recording folder (either may be missing after a crash)."""

    directory: Path
    stem: str
    seq: int
    log: Path | None
    calls: Path | None

    @property
    def is_open(self) -> bool:
        """Still being written, or left open by a crash (``.open`` in a file name)."""
        return any(p is not None and ".open." in p.name for p in (self.log, self.calls))

    @property
    def paths(self) -> list[Path]:
        return [p for p in (self.log, self.calls) if p is not None]

    def size(self) -> int:
        """Bytes on disk of both files (0 for a file that vanished meanwhile)."""
        total = 0
        for path in self.paths:
            try:
                total += path.stat().st_size
            except FileNotFoundError:
                pass
        return total


def list_segments(directory: str | Path) -> list[Segment]:
    """The segments in ``directory`` by sequence number (files of other names are ignored).

    When a crash left two versions of one file (a closed ``.log`` and its
    finished ``.log.gz``), the plain one is listed: the compressed copy is
    removed by the recorder's next start.
    """
    found: dict[str, dict[str, Path]] = {}
    seqs: dict[str, int] = {}
    for path in Path(directory).iterdir():
        match = _NAME.match(path.name)
        if match is None:
            continue
        stem = path.name.split(".", 1)[0]
        seqs[stem] = int(match.group(2))
        kind = match.group(4)
        current = found.setdefault(stem, {}).get(kind)
        if current is None or _rank(path) < _rank(current):
            found[stem][kind] = path
    return sorted(
        (Segment(Path(directory), stem, seqs[stem], files.get("log"), files.get("calls")) for stem, files in found.items()),
        key=lambda s: (s.seq, s.stem),
    )


def _rank(path: Path) -> int:
    """Which of two versions of one file counts: open (being written) < plain < gzipped."""
    name = path.name
    return 0 if ".open." in name else (2 if name.endswith(".gz") else 1)


def is_recording(path: str | Path) -> bool:
    """Whether ``path`` is a folder holding at least one segment sidecar."""
    path = Path(path)
    return path.is_dir() and any(s.calls is not None for s in list_segments(path))


def _open_text(path: Path) -> IO[str]:
    if path.name.endswith(".gz"):
        return gzip.open(path, "rt", encoding="ascii", newline="\n")
    return open(path, encoding="ascii", newline="\n")


def read_header(calls: Path) -> dict[str, Any]:
    """The sidecar's header (its first line).

    :raises LogFormatError: not a recording sidecar, or a format version this build cannot read.
    """
    with _open_text(calls) as file:
        first = file.readline()
    return _parse_header(calls, first)


def _parse_header(path: Path, line: str) -> dict[str, Any]:
    if not line.startswith("H ") or not line.endswith("\n"):
        raise LogFormatError(str(path), 1, "expected the recording header 'H {...}' as the first line")
    try:
        header = json.loads(line[2:])
    except ValueError as error:
        raise LogFormatError(str(path), 1, f"header is not JSON: {error}") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise LogFormatError(str(path), 1, f"not a {FORMAT} sidecar")
    if header.get("version") != VERSION:
        raise LogFormatError(str(path), 1, f"format version {header.get('version')!r}: this build reads {VERSION}")
    for key in ("run", "index", "wall_offset_us", "channel"):
        if key not in header:
            raise LogFormatError(str(path), 1, f"header has no {key!r}")
    return header


# ---------------------------------------------------------------- reading back


@dataclass(slots=True)
class SegmentReader:
    """The calls of one segment, in order, as the daemon made them.

    Iterating yields tuples, by kind:

    - ``(FRAME, t, msg, args, kwargs)``: ``on_frame(msg, t, *args, **kwargs)``;
    - ``(STEP, t, tokens, sent)`` and ``(SHUTDOWN, t, tokens, sent)``: the call
      and the frames it returned (candump tokens), the first ``sent`` of them put on the bus;
    - ``(BUS_ERROR, t)``, ``(BUS_OK, t)``;
    - ``(NOT_SENT, t, positions)``: ``not_sent`` of the frames the last ``step`` (or
      ``shutdown_frames``) returned at these positions;
    - ``(GAP, cycles)``: calls of this many cycles were not recorded here.

    ``t`` is the core's time in seconds, exactly as given. After iterating,
    :attr:`trailer` is the closing line's content (None if the segment was
    not closed) and :attr:`torn` says that the end was cut by a crash or is
    still being written (an open segment is read up to its last complete line).

    :attr:`tail_frames` counts the log's frames past the sidecar's last whole
    record: the log is written before the sidecar, so a crash between the two
    leaves frames whose cycles have no record (and, in an open or recovered
    segment, a log cut shorter than a record leaves that record's first
    frames). ``tail=False`` counts them without yielding them: the replay
    ends a run at its last record (docs/daemon.md, "After a crash").

    :raises LogFormatError: a malformed line in a closed segment, or a sidecar
        that refers to frames its log does not have.
    """

    segment: Segment
    tail: bool = True  # yield the frames past the last record (False: only count them in tail_frames)
    header: dict[str, Any] = field(init=False)
    trailer: dict[str, Any] | None = field(init=False, default=None)
    torn: bool = field(init=False, default=False)
    frames: int = field(init=False, default=0)
    tail_frames: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        if self.segment.calls is None:
            raise LogFormatError(str(self.segment.log), 0, "segment without its .calls sidecar")
        self.header = read_header(self.segment.calls)

    def __iter__(self) -> Iterator[tuple[Any, ...]]:
        segment = self.segment
        offset = int(self.header["wall_offset_us"])
        frames = self._frames()
        path = segment.calls
        assert path is not None
        with _open_text(path) as file:
            lines = file.read().split("\n")
        if lines[-1] == "":
            lines.pop()
        elif segment.is_open:  # the last line is still being written (or was cut by a crash)
            lines.pop()
            self.torn = True
        else:
            raise LogFormatError(str(path), len(lines), "the last line of a closed segment has no newline")
        # an open segment, or one a crash left open and the next start closed: its two files may end at
        # different points (a power cut syncs neither in order), so it is read up to where both agree
        lenient = segment.is_open or (lines[-1].startswith("C ") and '"closed": "recovered"' in lines[-1])

        short = False  # the log ended before the frames a sidecar line refers to (an open segment's end)

        tail = self.tail

        def feed(count: int, number: int) -> Iterator[tuple[Any, ...]]:
            """The next ``count`` frames of the log, for one record; all of them or (``short``) none of them."""
            nonlocal short
            batch = list(islice(frames, count))
            if len(batch) < count:
                if not lenient:
                    raise LogFormatError(str(path), number, f"refers to frame {self.frames + len(batch) + 1}, but "
                                         f"{segment.log} has only {self.frames + len(batch)}")
                short = self.torn = True
                self.tail_frames += len(batch)  # a record the log has only the start of: its frames are a tail
                if not tail:
                    return
            self.frames += len(batch)
            for frame in batch:
                yield FRAME, from_us(to_us(frame.timestamp) - offset), frame.to_message(), (), {}

        for number, line in enumerate(lines[1:], 2):
            try:
                letter, _, rest = line.partition(" ")
                kind = _KINDS.get(letter)
                if kind is STEP or kind is SHUTDOWN:
                    t_text, fed_text, sent_text, *tokens = rest.split(" ")
                    yield from feed(int(fed_text), number)
                    if short:
                        return
                    for token in tokens:
                        parse_frame_token(token)  # a malformed token is an error here, not at the comparison
                    yield kind, from_us(int(t_text)), tokens, int(sent_text)
                elif kind is NOT_SENT:
                    t_text, fed_text, *positions = rest.split(" ")
                    yield from feed(int(fed_text), number)
                    if short:
                        return
                    yield kind, from_us(int(t_text)), [int(p) for p in positions]
                elif kind is not None:
                    t_text, fed_text = rest.split(" ")
                    yield from feed(int(fed_text), number)
                    if short:
                        return
                    yield kind, from_us(int(t_text))
                elif letter == "F":
                    fed_text, extras_text = rest.split(" ", 1)
                    extras = json.loads(extras_text)
                    yield from feed(int(fed_text), number)
                    for call in feed(1, number):
                        _, t, msg, _, _ = call
                        if "is_rx" in extras:
                            msg.is_rx = bool(extras["is_rx"])
                        yield FRAME, t, msg, tuple(extras.get("args", ())), dict(extras.get("kwargs", {}))
                    if short:
                        return
                elif letter == "D":
                    yield GAP, int(rest)
                elif letter == "C":
                    self.trailer = json.loads(rest)
                    if number != len(lines):
                        raise LogFormatError(str(path), number, "the trailer 'C' is not the last line")
                else:
                    raise ValueError(f"unknown line kind {letter!r}")
            except (ValueError, TypeError, AttributeError) as error:
                if segment.is_open and number == len(lines):
                    self.torn = True
                    return
                raise LogFormatError(str(path), number, f"{error}: {line[:120]!r}") from None
        # frames after the sidecar's last line were fed as well (the sidecar is written after the log), but
        # no record says what came after them: a crash between the two writes (the class docstring)
        for frame in frames:
            self.tail_frames += 1
            if tail:
                self.frames += 1
                yield FRAME, from_us(to_us(frame.timestamp) - offset), frame.to_message(), (), {}
        if self.trailer is None:
            self.torn = True

    def _frames(self) -> Iterator[Frame]:
        """The log's frames; an open segment's only up to its last complete line."""
        log = self.segment.log
        if log is None:
            return iter(())
        if not self.segment.is_open:
            return iter(CandumpReader(log, max_time_gap=None))  # times as recorded: exact, whatever the gaps
        return self._open_frames(log)

    def _open_frames(self, log: Path) -> Iterator[Frame]:
        with open(log, "rb") as file:
            data = file.read()
        end = data.rfind(b"\n") + 1
        if end < len(data):
            self.torn = True
        for number, raw in enumerate(data[:end].decode("ascii", "replace").splitlines(), 1):
            try:
                frame = parse_candump_line(raw)
            except ValueError:
                self.torn = True  # cut by a power cut before it was synced: stop here
                return
            if frame is not None:
                yield frame


@dataclass(slots=True)
class Run:
    """The segments of one daemon run (one core from start to stop), in order."""

    run: str
    segments: list[Segment]
    headers: list[dict[str, Any]]

    @property
    def starts_mid_run(self) -> bool:
        """The run's first segments are gone (deleted by the size limit, or not copied)."""
        return int(self.headers[0]["index"]) != 0

    @property
    def missing(self) -> list[int]:
        """Indexes of segments missing between the first and the last one present."""
        have = [int(h["index"]) for h in self.headers]
        return sorted(set(range(have[0], have[-1] + 1)) - set(have))


@dataclass(slots=True)
class Recording:
    """A recording folder: its segments grouped into runs, in the order they were written.

    :raises LogFormatError: a sidecar that is not a recording's, or of an unknown version.
    """

    directory: Path
    runs: list[Run] = field(init=False)
    orphans: list[Segment] = field(init=False)  # logs without a sidecar: not replayable as a recording

    def __post_init__(self) -> None:
        self.directory = Path(self.directory)
        self.runs = []
        self.orphans = []
        by_run: dict[str, Run] = {}
        for segment in list_segments(self.directory):
            if segment.calls is None:
                self.orphans.append(segment)
                continue
            header = read_header(segment.calls)
            run = by_run.get(header["run"])
            if run is None:
                run = by_run[header["run"]] = Run(header["run"], [], [])
                self.runs.append(run)
            run.segments.append(segment)
            run.headers.append(header)

    @property
    def segments(self) -> list[Segment]:
        return [s for run in self.runs for s in run.segments]


def message_of(token: str) -> can.Message:
    """The :class:`can.Message` of a candump token (for decoding a recorded frame)."""
    return parse_frame_token(token).to_message()
