"""CAN logs: the :class:`Frame` record, a fast candump ``-L`` reader and writer, and
:func:`open_log` for every format python-can reads (hot path for replay).

candump ``-L`` lines look like ``(1436509052.249713) vcan0 123#11223344``. The
frame token follows can-utils' ``lib.c`` (``parse_canframe``/``sprint_canframe``):

=====================================  =========================================
``123#11223344``                       standard (3 hex digits) data frame
``12345678#1122``                      extended (8 hex digits) data frame
``123##1112233``                       CAN FD: flags nibble (BRS 0x1, ESI 0x2), data
``123#R`` / ``123#R5``                 remote frame, optional requested length 0..8
``20000080#0000000000000000``          error frame: CAN_ERR_FLAG 0x20000000 in the
                                       8-digit id; the rest of the id is the error class
=====================================  =========================================

Like ``lib.c`` the reader also takes lower-case hex, ``.`` between data bytes
and the ``_<dlc>`` suffix of 8-byte classic frames (the raw DLC is dropped:
:class:`Frame` has no field for it). It also takes the trailing ``R``/``T``
direction column that python-can's writer appends. It is stricter than
``lib.c`` where ``lib.c`` silently accepts garbage: a standard id above 0x7FF,
more than 8 bytes in a classic frame, more than 64 in a CAN FD frame, an odd
number of hex digits, or anything after the frame all raise
:class:`~dbw_bridge.errors.LogFormatError` naming ``file:line`` and what was
expected.

A remote frame carries no payload; its :attr:`Frame.data` is ``bytes(n)``
(zeros) so that ``len(data)`` is the requested length (DLC). The timestamp is
digits with at most one ``.`` in parentheses (candump writes ``%010lu.%06lu``).

Every reader checks the log's time (see :class:`TimeCheck`): a timestamp must be
finite, neighbouring frames more than :data:`MAX_TIME_GAP_S` (a day) of bus time
apart are an error naming the line unless ``max_time_gap=None``, and a frame stamped
earlier than the one before it is given that frame's time (clamped), counted and
reported (count and first line), so every consumer sees time that never goes back.
A log that cannot be opened is a :class:`~dbw_bridge.errors.FileError`; a garbage,
empty or truncated file (gzip, BLF, or a text log cut inside its last line) is a
:class:`~dbw_bridge.errors.LogFormatError`: no cut frame vanishes silently.
"""

from __future__ import annotations

import binascii
import contextlib
import gzip
import heapq
import io
import logging
import math
import os
import sys
import zlib
from collections.abc import Callable, Collection, Iterable, Iterator
from dataclasses import dataclass
from operator import attrgetter
from pathlib import Path
from types import TracebackType
from typing import IO, TYPE_CHECKING, Any, NamedTuple, Protocol

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .errors import DbwError, FileError, LogFormatError
from .fileio import NEW_FILE_FLAGS, describe, open_input, output_error, temporary_names

if TYPE_CHECKING:
    import can

# python-can is imported where a can.Message is made or another format is read, not at import:
# it costs about 0.1 s of start-up that a candump replay (``replay --decode-only``) does not need.

__all__ = [
    "CANDUMP_SUFFIXES",
    "CAN_EFF_FLAG",
    "CAN_ERR_FLAG",
    "CandumpReader",
    "CandumpWriter",
    "Frame",
    "FrameBatch",
    "frame_batches",
    "raw_batches",
    "MAX_TIME_GAP_S",
    "TimeCheck",
    "check_can_id",
    "check_channel_name",
    "LogSource",
    "MessageFormatter",
    "PythonCanLogReader",
    "RawFrame",
    "format_candump_line",
    "format_candump_stamp",
    "format_frame_token",
    "merge_logs",
    "open_log",
    "parse_candump_line",
    "parse_frame_token",
    "supported_suffixes",
]

log = logging.getLogger(__name__)

#: SocketCAN's flag for 29-bit ids; :meth:`CandumpReader.iter_raw` sets it on extended ids.
CAN_EFF_FLAG = 0x80000000
#: SocketCAN's error-frame flag, as candump writes it in the 8-digit id of an error frame.
CAN_ERR_FLAG = 0x20000000
_CAN_ERR_MASK = 0x1FFFFFFF
CANFD_BRS = 0x01
CANFD_ESI = 0x02

#: Suffixes read by our candump reader (after an optional ``.gz``).
CANDUMP_SUFFIXES = (".log", ".candump")
_WARN_FIRST = 5
_WARN_EVERY = 1000
#: Neighbouring frames of one log more than this far apart [s of bus time] are an error (a wild
#: timestamp, or two recordings glued together) unless the reader is given ``max_time_gap=None``.
MAX_TIME_GAP_S = 86400.0
_NO_LIMIT = sys.float_info.max  # finite: an infinite timestamp still fails the check
#: Bytes of log text :meth:`CandumpReader.batches` parses at once (memory stays flat).
CHUNK_BYTES = 1 << 22


def check_can_id(can_id: int, extended: bool = False) -> int:
    """``can_id`` if it fits a standard (11-bit) or, with ``extended``, a 29-bit id.

    :raises ValueError: the id does not fit (the message says how to write a 29-bit id).
    """
    if extended:
        if not 0 <= can_id <= _CAN_ERR_MASK:
            raise ValueError(f"extended id 0x{can_id:X} does not fit 29 bits")
    elif not 0 <= can_id <= 0x7FF:
        raise ValueError(f"standard id 0x{can_id:X} does not fit 11 bits (0..0x7FF); "
                         "a 29-bit id takes 8 hex digits or an 'x' suffix")
    return can_id


def check_channel_name(channel: str) -> str:
    """``channel`` if candump can write and read it: printable, no whitespace, not empty.

    :raises ValueError: otherwise.
    """
    if not channel or not channel.isprintable() or any(c.isspace() for c in channel):
        raise ValueError(f"channel {channel!r} cannot be a candump channel name "
                         "(printable characters without spaces)")
    return channel


class TimeCheck:
    """The time rule every reader applies to the frames it yields, and what it saw.

    Use ``if not 0.0 <= t - last <= check.max_gap: t = check.odd(t, last, where)`` then
    ``last = t`` with ``last`` starting at ``-inf``: one comparison per frame on the fast
    path. :meth:`odd` handles the first frame, raises on a non-finite time or a jump beyond
    the limit, and clamps a frame earlier than the one before to that frame's time.
    """

    def __init__(self, path: str, max_time_gap: float | None = MAX_TIME_GAP_S, unit: str = "line") -> None:
        self.path = path
        self.max_gap = _NO_LIMIT if max_time_gap is None else float(max_time_gap)
        self.unit = unit
        self.backwards = 0  #: frames clamped because their time was earlier than the frame before
        self.first_backwards: int | None = None  #: line (or frame) number of the first
        self.max_backwards_s = 0.0  #: the largest step back [s]

    def _where(self, where: int) -> int | None:
        return where if self.unit == "line" else None

    def _fail(self, where: int, problem: str) -> LogFormatError:
        prefix = "" if self.unit == "line" else f"frame {where}: "
        return LogFormatError(self.path, self._where(where), prefix + problem)

    def odd(self, timestamp: float, last: float, where: int) -> float:
        """The time to use for a frame that failed the fast check (see the class docstring)."""
        if not math.isfinite(timestamp):
            raise self._fail(where, f"timestamp {timestamp!r} is not a finite number")
        if last == -math.inf:
            return timestamp
        step = timestamp - last
        if abs(step) > self.max_gap:
            direction = "ahead of" if step > 0 else "back from"
            raise self._fail(where, f"time jumps {abs(step):.6g} s {direction} the frame before, more than "
                                    f"{self.max_gap:g} s of bus time (a wild timestamp, or logs glued "
                                    "together); pass --allow-time-gaps if the log really has such a gap")
        self.backwards += 1
        if self.first_backwards is None:
            self.first_backwards = where
        self.max_backwards_s = max(self.max_backwards_s, -step)
        return last

    def report(self) -> dict[str, Any]:
        """For a summary: ``{"backwards": n, "first": "file:line", "max_step_back_s": s}``."""
        first = None
        if self.first_backwards is not None:
            first = f"{self.path}:{self.first_backwards}" if self.unit == "line" else \
                f"{self.path}: frame {self.first_backwards}"
        return {"backwards": self.backwards, "first": first, "max_step_back_s": self.max_backwards_s}

    def warn(self) -> None:
        """Log the clamped frames, if any (once, at the end of the log)."""
        if self.backwards:
            log.warning("%s: %d frame(s) stamped earlier than the frame before them (first at %s %d, "
                        "up to %.6g s back): each is given the time of the frame before",
                        self.path, self.backwards, self.unit, self.first_backwards, self.max_backwards_s)


class Frame(NamedTuple):
    """One CAN frame of a log; immutable and cheap (a tuple).

    ``data`` is the payload; for a remote frame it is ``bytes(dlc)``, zeros
    whose length is the requested DLC. ``arbitration_id`` has no flag bits;
    for an error frame it is the error class (the id without CAN_ERR_FLAG).
    """

    timestamp: float
    channel: str | int | None
    arbitration_id: int
    data: bytes
    is_extended_id: bool = False
    is_fd: bool = False
    is_remote: bool = False
    is_error: bool = False
    bitrate_switch: bool = False
    error_state_indicator: bool = False

    def to_message(self) -> can.Message:
        """This frame as a :class:`can.Message` (for a bus or python-can's writers)."""
        import can

        return can.Message(
            timestamp=self.timestamp,
            arbitration_id=self.arbitration_id,
            is_extended_id=self.is_extended_id,
            is_remote_frame=self.is_remote,
            is_error_frame=self.is_error,
            channel=self.channel,
            dlc=len(self.data),
            data=None if self.is_remote else self.data,
            is_fd=self.is_fd,
            bitrate_switch=self.bitrate_switch,
            error_state_indicator=self.error_state_indicator,
        )

    @classmethod
    def from_message(cls, msg: can.Message) -> Frame:
        """The frame of a :class:`can.Message` (a remote frame's DLC becomes ``bytes(dlc)``)."""
        data = bytes(msg.dlc) if msg.is_remote_frame else bytes(msg.data or b"")
        return cls(float(msg.timestamp), msg.channel, msg.arbitration_id, data,
                   bool(msg.is_extended_id), bool(msg.is_fd), bool(msg.is_remote_frame),
                   bool(msg.is_error_frame), bool(msg.bitrate_switch),
                   bool(msg.error_state_indicator))


#: ``(timestamp, channel, can_id, data)`` from :meth:`CandumpReader.iter_raw`;
#: ``can_id`` carries :data:`CAN_EFF_FLAG` for a 29-bit id.
RawFrame = tuple[float, str, int, bytes]


class LogSource(Protocol):
    """What :func:`open_log` returns: an iterable of frames and a context manager."""

    bad_lines: int

    def __iter__(self) -> Iterator[Frame]: ...
    def __enter__(self) -> LogSource: ...
    def __exit__(self, *exc: object) -> None: ...


class _Bad(Exception):
    """A line that does not parse; carries the problem text for LogFormatError."""


_new_frame = tuple.__new__
_HEXSET = frozenset("0123456789ABCDEFabcdef")
_TS_CHARS = b"(0123456789."  # stripped from the left of "(ts)": exactly ")" must remain


def _hex_data(text: str, what: str) -> bytes:
    """Hex digits with optional '.' separators (as lib.c allows) -> bytes."""
    digits = text.replace(".", "")
    if len(digits) % 2 or not _HEXSET.issuperset(digits):
        raise _Bad(f"expected {what} as pairs of hex digits, got {text!r}")
    return bytes.fromhex(digits)


def _parse_frame_token(token: str) -> tuple[int, bytes, bool, bool, bool, bool, bool, bool]:
    """Parse ``<id>#<data>`` -> (id, data, ext, fd, remote, error, brs, esi); raises _Bad."""
    sep = token.find("#")
    id_text = token[:sep] if sep >= 0 else token
    if sep not in (3, 8) or not _HEXSET.issuperset(id_text):
        raise _Bad(f"expected a CAN id of 3 or 8 hex digits then '#', got {token!r}")
    can_id = int(id_text, 16)
    rest = token[sep + 1:]
    extended = sep == 8
    error = False
    if extended:
        if can_id & CAN_ERR_FLAG:
            error, extended = True, False
            can_id &= _CAN_ERR_MASK
        elif can_id > _CAN_ERR_MASK:
            raise _Bad(f"extended id {id_text} has flag bits above 29 bits set "
                       "(only CAN_ERR_FLAG 0x20000000 is valid there)")
    elif can_id > 0x7FF:
        raise _Bad(f"standard id 0x{can_id:03X} is above 0x7FF; 29-bit ids take 8 hex digits")

    if rest[:1] in ("R", "r"):  # remote frame, optional length digit
        if error:
            raise _Bad("an error frame cannot be a remote frame")
        length = rest[1:]
        if length and (len(length) != 1 or length not in "012345678"):
            raise _Bad(f"expected 'R' or 'R' plus one length digit 0..8, got {rest!r}")
        return can_id, bytes(int(length or 0)), extended, False, True, False, False, False

    if rest[:1] == "#":  # CAN FD: flags nibble then data
        if error:
            raise _Bad("an error frame cannot be a CAN FD frame")
        if len(rest) < 2 or rest[1] not in _HEXSET:
            raise _Bad(f"expected a CAN FD flags hex digit after '##', got {token!r}")
        flags = int(rest[1], 16)
        data = _hex_data(rest[2:], "CAN FD data")
        if len(data) > 64:
            raise _Bad(f"CAN FD frame has {len(data)} data bytes, expected at most 64")
        return (can_id, data, extended, True, False, False,
                bool(flags & CANFD_BRS), bool(flags & CANFD_ESI))

    data_text, _, dlc_text = rest.partition("_")
    data = _hex_data(data_text, "data")
    if len(data) > 8:
        raise _Bad(f"classic CAN frame has {len(data)} data bytes, expected at most 8 "
                   "(CAN FD frames use '##<flags>')")
    if _:
        if len(data) != 8 or len(dlc_text) != 1 or dlc_text not in "9ABCDEFabcdef":
            raise _Bad(f"expected a raw DLC 9..F after '_' on an 8-byte frame, got {rest!r}")
    return can_id, data, extended, False, False, error, False, False


def parse_candump_line(line: str) -> Frame | None:
    """Parse one candump ``-L`` line; None for a blank line.

    This is the careful (slow) path that the reader falls back to; it says what
    was expected. :raises ValueError: with the problem (no file or line).
    """
    try:
        return _parse_line(line)
    except _Bad as error:
        raise ValueError(str(error)) from None


def _parse_line(line: str) -> Frame | None:
    fields = line.split()
    if not fields:
        return None
    if len(fields) == 4 and fields[3] in ("R", "T", "r", "t"):
        fields = fields[:3]
    if len(fields) != 3:
        raise _Bad(f"expected '(timestamp) channel id#data', got {len(fields)} fields: {line.strip()!r}")
    ts_text, channel, token = fields
    if not channel.isprintable():
        raise _Bad(f"expected a channel name of printable characters, got {channel!r}")
    if len(ts_text) < 3 or ts_text[0] != "(" or ts_text[-1] != ")" or \
            ts_text[1:-1].strip("0123456789.") or ts_text.count(".") > 1 or not ts_text[1:-1].strip("."):
        raise _Bad(f"expected a timestamp like '(1436509052.249713)', got {ts_text!r}")
    timestamp = float(ts_text[1:-1])
    can_id, data, ext, fd, remote, error, brs, esi = _parse_frame_token(token)
    return Frame(timestamp, channel, can_id, data, ext, fd, remote, error, brs, esi)


def _open_binary(path: Path) -> IO[bytes]:
    """The file, decompressed when it ends in ``.gz``. :raises FileError: cannot be opened."""
    handle = open_input(path)
    if path.suffix.lower() == ".gz":
        return gzip.GzipFile(fileobj=handle, mode="rb")  # closing it leaves handle open: see _close
    return handle


def _close(file: IO[bytes]) -> None:
    inner = getattr(file, "fileobj", None)
    file.close()
    if inner is not None:
        inner.close()


#: What a broken compressed stream raises while it is read (gzip: not gzip data, cut short, bad CRC).
_STREAM_ERRORS = (EOFError, zlib.error, gzip.BadGzipFile)
#: ... and any other read failure (an I/O error: FileError).
_READ_ERRORS = (*_STREAM_ERRORS, OSError)


def _stream_error(path: Path, line_number: int, error: BaseException) -> DbwError:
    """The error a failed read of ``path`` at ``line_number`` means."""
    if isinstance(error, EOFError):
        return LogFormatError(str(path), line_number, f"truncated: the compressed data ends early ({error})")
    if isinstance(error, (zlib.error, gzip.BadGzipFile)):
        return LogFormatError(str(path), line_number, f"not valid gzip data ({error})")
    return FileError(str(path), f"cannot read: {describe(error)}")  # type: ignore[arg-type]


class CandumpReader:
    """Fast reader of candump ``-L`` logs: iterate for :class:`Frame` objects.

    A malformed line raises :class:`LogFormatError` (``file:line: problem``);
    with ``skip_bad_lines`` it is skipped and counted in :attr:`bad_lines`, the
    first 5 and then every 1000th are logged as warnings (so a corrupt file
    cannot flood the log), and a total is logged at the end.
    ``path`` may end in ``.gz``.

    :meth:`iter_raw` is the replay fast path: plain tuples, optionally only
    the ids that matter (see there).
    """

    def __init__(self, path: str | os.PathLike[str], skip_bad_lines: bool = False,
                 max_time_gap: float | None = MAX_TIME_GAP_S) -> None:
        """:raises FileError: the file cannot be opened."""
        self.path = Path(path)
        self.skip_bad_lines = skip_bad_lines
        self.bad_lines = 0
        self.time = TimeCheck(str(self.path), max_time_gap)
        self._file: IO[bytes] | None = _open_binary(self.path)
        self._channels: dict[bytes, str] = {}
        self._std_ids: dict[bytes, int] = {}
        self._ext_ids: dict[bytes, int] = {}

    def __enter__(self) -> CandumpReader:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (safe to call twice)."""
        if self._file is not None:
            _close(self._file)
            self._file = None

    def _lines(self) -> IO[bytes]:
        if self._file is None:
            raise ValueError(f"{self.path}: reader is closed")
        return self._file

    def _bad(self, line_number: int, problem: str) -> None:
        """Raise, or count and (rate-limited) warn about, a malformed line."""
        if not self.skip_bad_lines:
            raise LogFormatError(str(self.path), line_number, problem)
        self.bad_lines += 1
        n = self.bad_lines
        if n <= _WARN_FIRST or n % _WARN_EVERY == 0:
            log.warning("%s:%d: skipped bad line (%d so far): %s", self.path, line_number, n, problem)

    def _slow(self, line: bytes, line_number: int, bad: Callable[[int, str], None] | None = None) -> Frame | None:
        """Careful parse with a precise error (``bad``, default :meth:`_bad`); None for blank or skipped lines."""
        bad = bad or self._bad
        try:
            text = line.decode("ascii")
        except UnicodeDecodeError:
            bad(line_number, f"expected ASCII text, got {line[:80]!r}")
            return None
        try:
            return _parse_line(text)
        except _Bad as error:
            bad(line_number, str(error))
            return None

    def _channel(self, raw: bytes) -> str:
        channel = self._channels.get(raw)
        if channel is None:
            channel = raw.decode("ascii")
            if not channel.isprintable():
                raise ValueError(f"channel {channel!r} has control characters")
            self._channels[raw] = channel
        return channel

    def _finish(self) -> None:
        """End of the file: log the total of skipped lines and close (like python-can's readers)."""
        if self.bad_lines:
            log.warning("%s: skipped %d bad line(s) in total", self.path, self.bad_lines)
        self.time.warn()
        self.close()

    def _learn_id(self, key: bytes) -> int | None:
        """Validate an id key (``123#`` or ``12345678#``) once and cache it.

        None: not the id of a plain data frame (garbage, error flag, flag bits),
        so the line goes the careful way.
        """
        text = key[:-1]
        if key[-1:] != b"#" or len(text) not in (3, 8) or \
                not _HEXSET.issuperset(text.decode("latin-1")):
            return None
        can_id = int(text, 16)
        if len(text) == 3:
            if can_id > 0x7FF:
                return None
            self._std_ids[key] = can_id
        else:
            if can_id > _CAN_ERR_MASK:
                return None
            self._ext_ids[key] = can_id
        return can_id

    def __iter__(self) -> Iterator[Frame]:
        return self._scan(None, None, False, frames=True)

    def iter_raw(self, ids: Collection[int] | None = None) -> Iterator[RawFrame]:
        """Yield ``(timestamp, channel, can_id, data)`` tuples of data frames: the replay path.

        ``can_id`` has :data:`CAN_EFF_FLAG` set for a 29-bit id (SocketCAN's
        convention), so 0x100 and the extended 0x00000100 stay apart. Remote and
        error frames are not yielded. With ``ids`` (ids as above), lines of other
        ids are dropped after looking at their id text only: their payload is
        neither decoded nor validated, which is what makes this fast when most
        of a log is ids the consumer ignores (an id written in mixed case, which
        candump never does, is not recognised). Lines that are yielded are
        checked as strictly as by iteration.

        :raises ValueError: an id in ``ids`` that does not fit 11 (or, with the flag, 29) bits.
        """
        return self._scan(ids, None, False, frames=False)

    def _scan(self, ids: Collection[int] | None, wanted: set[bytes] | None, any_ext: bool, *, frames: bool,
              lines: Iterable[tuple[int, bytes]] | None = None,
              bad: Callable[[int, str], None] | None = None) -> Iterator[Any]:
        """The one candump line loop: :class:`Frame` objects (``frames``; every frame kind, ``ids`` None) or
        :meth:`iter_raw`'s tuples of the data frames of ``ids`` (``wanted``/``any_ext``: their id texts, from
        ``ids`` when ``wanted`` is None).

        Over the whole file (``lines`` None) with the time rule, the reader's ``_bad``, the end-of-file
        report and read errors naming the line. The batch reader runs its odd lines through it too
        (``lines``: ``(line number, line)`` pairs, times kept as read, ``bad`` recording): one set of
        line rules.

        The fast path covers classic data frames (the bulk of any log) with a few C-level calls and
        dict look-ups: ids (with their '#') and channels are validated once and cached, unhexlify()
        validates the payload. Anything else, or anything odd, goes to _slow() and its precise errors.
        The time check is one chained comparison (see TimeCheck). Each kind of output has its own
        ``yield`` (a test of ``frames`` per frame) rather than a maker function: a call per frame costs
        more than the whole dict look-up.
        """
        if wanted is None and ids is not None:
            wanted, any_ext = _wanted_keys(ids)  # the id checks, on the first next() (a generator)
        whole = lines is None
        if whole:
            numbered: Iterable[tuple[int, bytes]] = enumerate(self._lines(), 1)
            odd, gap, bad = self.time.odd, self.time.max_gap, self._bad
        else:
            numbered, odd, gap = lines, _keep_time, math.inf  # type: ignore[assignment]
        new, frame_cls, unhex = _new_frame, Frame, binascii.unhexlify
        channels, std_ids, ext_ids = self._channels, self._std_ids, self._ext_ids
        slow, learn, ts_chars = self._slow, self._learn_id, _TS_CHARS
        last = -math.inf
        number = 0
        try:
            for number, line in numbered:
                try:
                    ts, ch, token = line.split()
                    if wanted is not None and token[:4] not in wanted and (
                            not any_ext or token[:9] not in wanted):
                        continue
                    # Only digits and '.' inside the parentheses (float() alone would take
                    # "1_0", "+1", "1e3", "nan"); a second '(' makes float() fail.
                    if ts[0] == 40 and ts.lstrip(ts_chars) == b")":
                        timestamp = float(ts[1:-1])
                        channel = channels.get(ch) or self._channel(ch)
                        can_id = std_ids.get(token[:4])
                        if can_id is None and token[3] == 35:
                            can_id = learn(token[:4])
                        if can_id is not None:
                            data = unhex(token[4:])
                            if len(data) <= 8:
                                if not 0.0 <= timestamp - last <= gap:
                                    timestamp = odd(timestamp, last, number)
                                last = timestamp
                                if frames:
                                    yield new(frame_cls, (timestamp, channel, can_id, data,
                                                          False, False, False, False, False, False))
                                else:
                                    yield timestamp, channel, can_id, data
                                continue
                        else:
                            can_id = ext_ids.get(token[:9])
                            if can_id is None:
                                can_id = learn(token[:9])
                            if can_id is not None:
                                data = unhex(token[9:])
                                if len(data) <= 8:
                                    if not 0.0 <= timestamp - last <= gap:
                                        timestamp = odd(timestamp, last, number)
                                    last = timestamp
                                    if frames:
                                        yield new(frame_cls, (timestamp, channel, can_id, data,
                                                              True, False, False, False, False, False))
                                    else:
                                        yield timestamp, channel, can_id | CAN_EFF_FLAG, data
                                    continue
                except (ValueError, IndexError, binascii.Error):
                    pass
                frame = slow(line, number, bad)
                if frame is None:
                    continue
                if not frames:
                    if frame.is_remote or frame.is_error:
                        continue
                    can_id = frame.arbitration_id | (CAN_EFF_FLAG if frame.is_extended_id else 0)
                    if ids is not None and can_id not in ids:
                        continue
                timestamp = frame.timestamp
                if not 0.0 <= timestamp - last <= gap:
                    timestamp = odd(timestamp, last, number)
                last = timestamp
                if frames:
                    yield frame if timestamp == frame.timestamp else frame._replace(timestamp=timestamp)
                else:
                    yield timestamp, str(frame.channel), can_id, frame.data
        except _READ_ERRORS as error:
            if not whole:
                raise
            raise _stream_error(self.path, number + 1, error) from error
        if whole:
            self._finish()

    def batches(self, ids: Collection[int] | None = None, chunk_bytes: int = CHUNK_BYTES) -> Iterator[FrameBatch]:
        """The frames of :meth:`iter_raw` as numpy arrays, a chunk of the file at a time: the batch path.

        The same frames as ``iter_raw(ids)`` (the same lines kept, dropped, refused; the same time
        rule, errors and counts, ``tests/test_canlog_batch.py``): the lines of the usual shape
        (``(digits[.digits]) channel id#hex``, optionally python-can's ``R``/``T`` column, a
        timestamp of at most 15 significant digits) are parsed with whole-array operations, every
        other line goes through :meth:`iter_raw`'s own line rules. Memory is bounded by
        ``chunk_bytes`` (and the longest line).

        :raises ValueError: an id in ``ids`` that does not fit 11 (or, with the flag, 29) bits.
        """
        wanted, any_ext = _wanted_keys(ids)  # the same id checks
        parser = _ChunkParser(self, ids, wanted, any_ext)
        file = self._lines()
        read = getattr(file, "read1", file.read)
        pending: list[bytes] = []
        size = 0
        failure: BaseException | None = None
        while True:
            try:
                block = read(chunk_bytes)
            except _READ_ERRORS as error:  # parse what arrived, then fail at the first line not read
                block, failure = b"", error
            if block:
                pending.append(block)
                size += len(block)
                if size < chunk_bytes:
                    continue
            data = b"".join(pending)
            pending.clear()
            # at the end of the file its last line counts even without a newline; after a read
            # error the cut line does not (the streaming reader fails there too)
            cut = len(data) if not block and failure is None else data.rfind(b"\n") + 1
            if block and cut == 0:  # one line longer than a chunk: read on
                pending.append(data)
                continue
            if cut < len(data):
                pending.append(data[cut:])
            size = len(data) - cut
            batch = parser.parse(data, cut)  # the first cut bytes, not copied out first
            if batch is not None:
                yield batch
            parser.raise_pending()
            if not block:
                break
        if failure is not None:
            raise _stream_error(self.path, parser.next_line, failure) from failure
        self._finish()


def _wanted_keys(ids: Collection[int] | None) -> tuple[set[bytes] | None, bool]:
    """The id texts (``123#``, ``0000ABCD#``, upper and lower case) of ``ids``, and whether any is 29-bit."""
    if ids is None:
        return None, False
    wanted: set[bytes] = set()
    any_ext = False
    for can_id in ids:
        if can_id & CAN_EFF_FLAG:
            check_can_id(can_id & ~CAN_EFF_FLAG, extended=True)
            text = f"{can_id & _CAN_ERR_MASK:08X}#"
            any_ext = True
        else:
            check_can_id(can_id)
            text = f"{can_id:03X}#"
        wanted.update((text.encode(), text.lower().encode()))
    return wanted, any_ext


# ---------------------------------------------------------------- batch reading (numpy)


@dataclass(slots=True)
class FrameBatch:
    """Data frames of a log as arrays, in log order: what :meth:`CandumpReader.batches` yields.

    Row ``i`` is the frame :meth:`CandumpReader.iter_raw` yields as
    ``(timestamps[i], channel_names[channels[i]], can_ids[i], bytes(data[i, :lengths[i]]))``.
    """

    timestamps: np.ndarray  #: float64 [s], after the time rule
    channels: np.ndarray  #: int32, index into ``channel_names``
    channel_names: list[str]  #: the reader's channel table (shared by its batches; it grows)
    can_ids: np.ndarray  #: uint32, CAN_EFF_FLAG on 29-bit ids
    lengths: np.ndarray  #: uint8, payload bytes
    data: np.ndarray  #: uint8 (rows, 8), or (rows, 64) when a CAN FD frame is in the batch; zero padded
    lines: np.ndarray  #: int64, the line (python-can formats: frame) number of each row

    def __len__(self) -> int:
        return len(self.timestamps)

    def rows(self) -> Iterator[RawFrame]:
        """The frames as :meth:`CandumpReader.iter_raw` tuples."""
        names = self.channel_names
        for t, c, i, n, row in zip(self.timestamps.tolist(), self.channels.tolist(), self.can_ids.tolist(),
                                   self.lengths.tolist(), self.data):
            yield t, names[c], i, row[:n].tobytes()

    def take(self, index: np.ndarray) -> FrameBatch:
        """The rows ``index`` (a bool mask or indices) as a batch."""
        return FrameBatch(self.timestamps[index], self.channels[index], self.channel_names, self.can_ids[index],
                          self.lengths[index], self.data[index], self.lines[index])


def frame_batches(frames: Iterable[Frame], ids: Collection[int] | None = None,
                  rows: int = 1 << 16) -> Iterator[FrameBatch]:
    """Data frames of any :class:`Frame` iterable (a python-can format's reader) as batches of ``rows``
    frames, with :meth:`CandumpReader.iter_raw`'s selection (remote and error frames left out, ids with
    CAN_EFF_FLAG on 29-bit ids); ``lines`` holds frame numbers."""
    def numbered() -> Iterator[tuple[int, RawFrame]]:
        for number, frame in enumerate(frames, 1):
            if frame.is_error or frame.is_remote:
                continue
            can_id = frame.arbitration_id | CAN_EFF_FLAG if frame.is_extended_id else frame.arbitration_id
            if ids is None or can_id in ids:
                channel = frame.channel
                yield number, (frame.timestamp, "" if channel is None else str(channel), can_id, frame.data)

    return raw_batches(numbered(), rows)


def raw_batches(frames: Iterable[tuple[int, RawFrame]], rows: int = 1 << 16) -> Iterator[FrameBatch]:
    """``(number, raw frame)`` pairs (any reader's, or several logs merged) as batches of ``rows`` frames."""
    names: list[str] = []
    codes: dict[str, int] = {}
    pending: list[tuple[int, RawFrame]] = []
    for item in frames:
        pending.append(item)
        if len(pending) >= rows:
            yield _batch_of(pending, names, codes)
            pending = []
    if pending:
        yield _batch_of(pending, names, codes)


def _batch_of(frames: list[tuple[int, RawFrame]], names: list[str], codes: dict[str, int]) -> FrameBatch:
    """Arrays of ``(number, raw frame)`` pairs (channels coded through ``names``/``codes``)."""
    n = len(frames)
    width = 8 if all(len(f[1][3]) <= 8 for f in frames) else 64
    data = np.zeros((n, width), dtype=np.uint8)
    lengths = np.empty(n, dtype=np.uint8)
    for row, (_, (_, _, _, payload)) in enumerate(frames):
        lengths[row] = len(payload)
        data[row, :len(payload)] = np.frombuffer(payload, dtype=np.uint8)
    channels = np.empty(n, dtype=np.int32)
    for row, (_, (_, channel, _, _)) in enumerate(frames):
        code = codes.get(channel)
        if code is None:
            code = codes[channel] = len(names)
            names.append(channel)
        channels[row] = code
    return FrameBatch(
        np.array([f[1][0] for f in frames], dtype=np.float64), channels, names,
        np.array([f[1][2] for f in frames], dtype=np.uint32), lengths, data,
        np.array([f[0] for f in frames], dtype=np.int64))


_TIME_DIGITS = 18  # digits of a timestamp parsed as an int64 (then only below 2**53: exact)
_EXACT = 1 << 53
_POW10 = 10.0 ** np.arange(_TIME_DIGITS + 1)  # exact doubles
_WINDOW = 72  # bytes of a line the whole-array parse looks at (a longer line takes the careful path)


_BYTES = np.uint64(0x0101010101010101)
_HIGH = np.uint64(0x8080808080808080)


def _words(padded: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """``width`` bytes of ``padded`` from each offset of ``at``, one row each (a copy; ``padded`` must
    have ``width`` bytes of slack at its end)."""
    return sliding_window_view(padded, width)[at]


def _word4(padded: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The 4 bytes of ``padded`` from each offset of ``at`` as one little-endian uint32 each: a gather of
    an unaligned word view, 2.5x a gather of 4-byte rows (``padded`` needs 4 bytes of slack)."""
    return np.ndarray((len(padded) - 3,), dtype="<u4", buffer=padded, strides=(1,))[at]


def _in_range(x: np.ndarray, low: int, high: int) -> np.ndarray:
    """Per byte of the uint64 words ``x`` (ASCII bytes: below 0x80), 0x80 where ``low <= byte <= high``.
    No byte carries into the next: each sum stays below 0x100."""
    above = (x + _BYTES * np.uint64(0x80 - low)) & _HIGH
    below = ~(x + _BYTES * np.uint64(0x7F - high)) & _HIGH
    return above & below


def _decimal8(word: np.ndarray) -> np.ndarray:
    """The value of eight ASCII digits in little-endian uint64 words (the first digit in the low byte)."""
    v = word - _BYTES * np.uint64(0x30)
    v = (v * np.uint64(10) + (v >> np.uint64(8))) & np.uint64(0x00FF00FF00FF00FF)
    v = (v * np.uint64(100) + (v >> np.uint64(16))) & np.uint64(0x0000FFFF0000FFFF)
    return (v * np.uint64(10000) + (v >> np.uint64(32))) & np.uint64(0xFFFFFFFF)


def _hex_value(chars: np.ndarray) -> np.ndarray:
    """The value of rows of (checked) hex digits, int64."""
    nibbles = ((chars & 0x0F) + 9 * (chars >> 6)).astype(np.int64)
    value = np.zeros(len(chars), dtype=np.int64)
    for k in range(chars.shape[1]):
        value = (value << 4) | nibbles[:, k]
    return value


@dataclass(frozen=True)
class _Template:
    """What each byte of a line of one shape must be, as uint64 masks per eight bytes (little-endian)."""

    words: int  # words that hold the line
    care: np.ndarray  # 0x80 in every byte of the line (ASCII check)
    literal_mask: np.ndarray  # 0xFF where a byte is a given character ...
    literal: np.ndarray  # ... this one
    digit: np.ndarray  # 0x80 where a byte is a decimal digit
    hex: np.ndarray  # 0x80 where a byte is a hex digit
    printable: np.ndarray  # 0x80 where a byte is printable (the channel)
    integer_digits: int
    fraction_at: int
    fraction_digits: int
    time_words: int
    channel_at: int
    channel_width: int
    id_at: int
    id_digits: int
    extended: bool
    data_at: int
    data_bytes: int


_TEMPLATES: dict[tuple[int, int, int, int], _Template] = {}


def _template(tsw: int, chw: int, tokw: int, dot: int) -> _Template:
    """The template of ``(digits[.digits]) channel id#hex`` lines: ``tsw`` bytes of timestamp field,
    its dot at ``dot`` within the digits (-1: none), a ``chw``-byte channel, a ``tokw``-byte token."""
    key = (tsw, chw, tokw, dot)
    template = _TEMPLATES.get(key)
    if template is not None:
        return template
    size = tsw + 1 + chw + 1 + tokw
    words = -(-size // 8)
    kinds = [""] * (8 * words)
    text = bytearray(8 * words)
    for i in range(size):
        kinds[i] = "lit"
    text[0], text[tsw - 1], text[tsw], text[tsw + 1 + chw] = 40, 41, 32, 32
    for i in range(1, tsw - 1):
        kinds[i] = "digit"
    if dot >= 0:
        kinds[1 + dot], text[1 + dot] = "lit", 46
    for i in range(tsw + 1, tsw + 1 + chw):
        kinds[i] = "printable"
    id_at = tsw + 2 + chw
    extended = tokw % 2 == 1
    id_digits = 8 if extended else 3
    for i in range(id_at, id_at + tokw):
        kinds[i] = "hex"
    kinds[id_at + id_digits], text[id_at + id_digits] = "lit", 35

    def mask(kind: str, byte: int) -> np.ndarray:
        return np.frombuffer(bytes(byte if k == kind else 0 for k in kinds), dtype="<u8").copy()

    integer = (tsw - 2) if dot < 0 else dot
    fraction = 0 if dot < 0 else tsw - 3 - dot
    template = _TEMPLATES[key] = _Template(
        words=words,
        care=np.frombuffer(bytes(0x80 if k else 0 for k in kinds), dtype="<u8").copy(),
        literal_mask=mask("lit", 0xFF),
        literal=np.frombuffer(bytes(text[i] if kinds[i] == "lit" else 0 for i in range(8 * words)),
                              dtype="<u8").copy(),
        digit=mask("digit", 0x80), hex=mask("hex", 0x80), printable=mask("printable", 0x80),
        integer_digits=integer, fraction_at=2 + dot if dot >= 0 else tsw - 1, fraction_digits=fraction,
        time_words=max(1, -(-(integer + fraction) // 8)),
        channel_at=tsw + 1, channel_width=chw, id_at=id_at, id_digits=id_digits, extended=extended,
        data_at=id_at + id_digits + 1, data_bytes=(tokw - id_digits - 1) // 2)
    return template


def _fields(marks: np.ndarray, kinds: np.ndarray, newline: np.ndarray, starts: np.ndarray, ends: np.ndarray,
            inner: np.ndarray, spaces: int) -> tuple[np.ndarray, list[np.ndarray]]:
    """The lines whose only marks are ``spaces`` single spaces between non-empty fields (so
    ``bytes.split()`` gives ``spaces + 1`` fields), and the positions of those spaces."""
    rows = np.flatnonzero(inner == spaces)
    last = newline[rows]
    ok = np.ones(len(rows), dtype=bool)
    previous = starts[rows] - 1
    positions = []
    for k in range(spaces, 0, -1):
        at = marks[last - k]
        ok &= (kinds[last - k] == 32) & (at > previous + 1)
        previous = at
        positions.append(at)
    ok &= ends[rows] > previous + 1
    return rows[ok], [p[ok] for p in positions]


def _keep_time(timestamp: float, last: float, where: int) -> float:
    return timestamp


class _ChunkParser:
    """Parses chunks of whole lines of one :class:`CandumpReader` into :class:`FrameBatch` es.

    Lines of the usual shape are parsed with whole-array operations, grouped by the widths of
    their fields; every other line goes through the reader's own line loop (``_scan``), so one set of
    rules decides. The time rule then runs over the chunk's frames in line order, as
    :class:`TimeCheck` would frame by frame (a running maximum is the clamp). Errors are raised
    in line order: the first bad line (unless skipped) or time error.
    """

    def __init__(self, reader: CandumpReader, ids: Collection[int] | None, wanted: set[bytes] | None,
                 any_ext: bool) -> None:
        self.reader = reader
        self.ids = ids
        self.wanted = wanted
        self.any_ext = any_ext
        self.all_ids = np.array(sorted(ids), dtype=np.int64) if ids is not None else None
        # the id texts iter_raw(ids) looks for, as the words the first bytes of a token make
        texts = sorted(wanted or ())
        self.std_keys = np.frombuffer(b"".join(t for t in texts if len(t) == 4) or b"", dtype="<u4")
        self.ext_keys = np.frombuffer(b"".join(t[:8] for t in texts if len(t) == 9) or b"", dtype="<u8")
        self.next_line = 1
        self.last = -math.inf
        self.names: list[str] = []
        self.codes: dict[str, int] = {}
        self._pending: Callable[[], None] | None = None
        self._buffer: np.ndarray | None = None
        self._below = np.zeros(0, dtype=bool)

    def raise_pending(self) -> None:
        """Raise the chunk's error (a bad line or a time error), if it had one, after its frames were yielded."""
        pending, self._pending = self._pending, None
        if pending is not None:
            pending()

    def _code(self, channel: str) -> int:
        code = self.codes.get(channel)
        if code is None:
            code = self.codes[channel] = len(self.names)
            self.names.append(channel)
        return code

    def _padded(self, text: bytes, size: int) -> np.ndarray:
        """``text[:size]``, a newline if it lacks its last one, then zeros so that a fixed-width window at
        any line start stays inside: one copy into a buffer kept from chunk to chunk (a new one each
        chunk, and ``text[:size]`` copied out before, cost 10 % of the parse in page faults and copies)."""
        length = size + (not text.endswith(b"\n", 0, size))
        if self._buffer is None or len(self._buffer) < length + _WINDOW:
            self._buffer = np.zeros(length + (length >> 3) + _WINDOW, dtype=np.uint8)  # room for longer chunks
            self._below = np.empty(len(self._buffer), dtype=bool)  # the whitespace test's result, kept too
        padded = self._buffer[:length + _WINDOW]
        padded[:size] = np.frombuffer(text, dtype=np.uint8, count=size)
        padded[size:] = 0
        padded[length - 1] = 10
        return padded

    def parse(self, text: bytes, size: int | None = None) -> FrameBatch | None:
        """The frames of ``text[:size]`` (whole lines; the file's last one may lack its newline)."""
        size = len(text) if size is None else size
        if not size:
            return None
        first = self.next_line
        padded = self._padded(text, size)
        buf = padded[:len(padded) - _WINDOW]
        marks = np.flatnonzero(np.less_equal(buf, 32, out=self._below[:len(buf)]))  # whitespace, controls, newlines
        kinds = buf[marks]
        newline = np.flatnonzero(kinds == 10)
        lines = len(newline)
        self.next_line = first + lines
        ends = marks[newline]
        starts = np.empty(lines, dtype=np.int64)
        starts[0] = 0
        starts[1:] = ends[:-1] + 1
        inner = np.diff(newline, prepend=-1) - 1  # marks inside each line
        threes, (p1, p2) = _fields(marks, kinds, newline, starts, ends, inner, 2)
        fallback = np.ones(lines, dtype=bool)
        fallback[threes] = False
        if self.wanted is not None:  # iter_raw(ids) drops a three-field line by its id text, unread
            keep = self._wanted(padded, p2 + 1)
            threes, p1, p2 = threes[keep], p1[keep], p2[keep]
        fours, (q1, q2, q3) = _fields(marks, kinds, newline, starts, ends, inner, 3)
        direction = buf[ends[fours] - 1] | 32  # python-can's R/T column: one letter after the third space
        is_rt = (q3 == ends[fours] - 2) & ((direction == 114) | (direction == 116))
        fours, q1, q2 = fours[is_rt], q1[is_rt], q2[is_rt]
        fallback[fours] = False
        rows = np.concatenate([threes, fours])
        pieces: list[tuple] = []
        rejected = self._parse_shaped(padded, rows, starts[rows], np.concatenate([p1, q1]),
                                      np.concatenate([p2, q2]), np.concatenate([ends[threes], ends[fours] - 2]),
                                      np.concatenate([np.zeros(len(threes), dtype=bool), np.ones(len(fours), dtype=bool)]),
                                      first, pieces)
        fallback[rejected] = True
        bad: list[tuple[int, str]] = []
        pieces.append(self._fallback(text, size, np.flatnonzero(fallback), starts, ends, first, bad))
        return self._checked(pieces, bad)

    def _wanted(self, padded: np.ndarray, token: np.ndarray) -> np.ndarray:
        """Lines whose token starts with a wanted id text (``XXX#``, ``XXXXXXXX#`` as ``iter_raw(ids)``
        looks them up: the bytes compared as one word; past a short token lies its newline, never a '#')."""
        keep = np.isin(_word4(padded, token), self.std_keys)
        if self.any_ext:
            head = _words(padded, token, 9)
            keep |= (head[:, 8] == 35) & np.isin(head[:, :8].copy().view("<u8").reshape(-1), self.ext_keys)
        return keep

    def _parse_shaped(self, padded: np.ndarray, rows: np.ndarray, starts: np.ndarray, p1: np.ndarray,
                      p2: np.ndarray, token_end: np.ndarray, four: np.ndarray, first: int,
                      pieces: list) -> np.ndarray:
        """Parse the well-shaped lines ``rows`` by groups of equal field widths into ``pieces``;
        returns the lines that need the careful path after all."""
        tsw, chw, tokw = p1 - starts, p2 - p1 - 1, token_end - p2 - 1
        fits = (tsw >= 3) & (tsw <= _TIME_DIGITS + 3) & (tsw + chw + tokw + 4 <= _WINDOW) & (
            ((tokw % 2 == 0) & (tokw >= 4) & (tokw <= 20)) | ((tokw % 2 == 1) & (tokw >= 9) & (tokw <= 25)))
        rejected = [rows[~fits]]
        keys = tsw | chw << 8 | tokw << 16
        fitting = np.flatnonzero(fits)
        if len(fitting):
            window = _words(padded, starts[fitting], _WINDOW)
            keys = keys[fitting]
            single = keys[0] if (keys == keys[0]).all() else None
            for key in [single] if single is not None else np.unique(keys).tolist():
                group = slice(None) if single is not None else np.flatnonzero(keys == key)
                rejected.append(self._parse_group(window[group], rows[fitting][group], key & 0xFF, (key >> 8) & 0xFF,
                                                  key >> 16, four[fitting][group], first, pieces))
        return np.concatenate(rejected)

    def _parse_group(self, g: np.ndarray, rows: np.ndarray, tsw: int, chw: int, tokw: int, four: np.ndarray,
                     first: int, pieces: list) -> np.ndarray:
        """Lines of one shape (``g``: their first bytes): ``(``, ``tsw - 2`` digits and at most one dot,
        ``)``, a ``chw``-byte channel, a ``tokw``-byte ``id#hex`` token. Returns the rows refused.

        The rows are split by where their dot is (the first remaining row's), each part checked
        against its byte template, eight bytes at a time."""
        refused = []
        left = np.arange(len(rows))
        if tsw == 3:  # "(.)" and "(5)": a lone dot is no number (the careful path says so)
            return rows
        for _ in range(4):
            if not len(left):
                break
            body = g[left[0], 1:tsw - 1].tobytes()
            dot = body.find(b".")
            sub = left if dot < 0 else left[g[left, 1 + dot] == 46]
            if dot < 0:
                sub = left[(g[left, 1:tsw - 1] != 46).all(axis=1)]
            done = self._parse_template(g[sub], rows[sub], _template(tsw, chw, tokw, dot), four[sub], first, pieces)
            refused.append(rows[sub][done])
            keep = np.ones(len(left), dtype=bool)
            keep[np.searchsorted(left, sub)] = False
            left = left[keep]
        refused.append(rows[left])
        return np.concatenate(refused)

    def _parse_template(self, g: np.ndarray, rows: np.ndarray, t: _Template, four: np.ndarray, first: int,
                        pieces: list) -> np.ndarray:
        """Parse the lines ``g`` of template ``t``; the mask of the rows refused (to the careful path)."""
        n = len(rows)
        if not n:
            return np.zeros(0, dtype=bool)
        words = g.view("<u8")
        care = t.words
        x = words[:, :care]
        digits = _in_range(x, 0x30, 0x39)
        hexes = digits | _in_range(x | _BYTES * 0x20, 0x61, 0x66)
        printable = _in_range(x, 0x21, 0x7E)
        bad = (x & t.care & _HIGH) | ((x & t.literal_mask) ^ t.literal) | ((digits & t.digit) ^ t.digit) \
            | ((hexes & t.hex) ^ t.hex) | ((printable & t.printable) ^ t.printable)
        ok = ~bad.any(axis=1)
        can_id = _hex_value(g[:, t.id_at:t.id_at + t.id_digits])
        ok &= can_id <= (_CAN_ERR_MASK if t.extended else 0x7FF)
        if t.extended:
            can_id |= CAN_EFF_FLAG
        # the timestamp: N / 10**f, exact (as float() of the text) for N below 2**53
        text = np.full((n, 8 * t.time_words), 48, dtype=np.uint8)
        lead = 8 * t.time_words - t.integer_digits - t.fraction_digits
        text[:, lead:lead + t.integer_digits] = g[:, 1:1 + t.integer_digits]
        text[:, lead + t.integer_digits:] = g[:, t.fraction_at:t.fraction_at + t.fraction_digits]
        number = np.zeros(n, dtype=np.uint64)
        for word in text.view("<u8").T:
            number = number * np.uint64(100_000_000) + _decimal8(word)
        ok &= number < _EXACT
        dropped = np.zeros(n, dtype=bool)
        if self.ids is not None:  # python-can's R/T lines are read whole, then kept by id value
            dropped = four & ok & ~np.isin(can_id, self.all_ids)
            ok &= ~dropped
        take = np.flatnonzero(ok)
        if len(take):
            size = t.data_bytes
            data = np.zeros((len(take), 8), dtype=np.uint8)
            if size:
                chars = g[take, t.data_at:t.data_at + 2 * size]
                nibbles = (chars & 0x0F) + 9 * (chars >> 6)
                data[:, :size] = (nibbles[:, 0::2] << 4) | nibbles[:, 1::2]
            stamps = number[take].astype(np.float64) / _POW10[t.fraction_digits]
            names = g[take, t.channel_at:t.channel_at + t.channel_width]
            if (names == names[0]).all():  # one channel (the usual case)
                codes = np.full(len(take), self._code(names[0].tobytes().decode("ascii")), dtype=np.int32)
            else:
                unique, index = np.unique(np.ascontiguousarray(names).view(f"S{t.channel_width}").reshape(-1),
                                          return_inverse=True)
                table = np.array([self._code(u.decode("ascii")) for u in unique.tolist()], dtype=np.int32)
                codes = table[index.reshape(-1)]
            pieces.append((rows[take] + first, stamps, codes, can_id[take].astype(np.uint32),
                           np.full(len(take), size, dtype=np.uint8), data))
        return ~ok & ~dropped

    def _fallback(self, text: bytes, size: int, rows: np.ndarray, starts: np.ndarray, ends: np.ndarray, first: int,
                  bad: list[tuple[int, str]]) -> tuple:
        """The odd lines of ``text[:size]`` through the reader's own loop (times kept as read; bad lines
        recorded). A last line without its newline ends at ``size``, where the parse gave it one."""
        lines = [(first + r, text[s:e + 1] if e < size else text[s:size] + b"\n")
                 for r, s, e in zip(rows.tolist(), starts[rows].tolist(), ends[rows].tolist())]
        record = lambda number, problem: bad.append((number, problem))  # noqa: E731
        scan = self.reader._scan
        # one line at a time, to know each frame's line (odd lines are few: a generator each is cheap)
        frames = [(number, frame) for number, line in lines
                  for frame in scan(self.ids, self.wanted, self.any_ext, frames=False, lines=((number, line),),
                                    bad=record)]
        n = len(frames)
        width = 8 if all(len(f[3]) <= 8 for _, f in frames) else 64
        data = np.zeros((n, width), dtype=np.uint8)
        for row, (_, f) in enumerate(frames):
            data[row, :len(f[3])] = np.frombuffer(f[3], dtype=np.uint8)
        return (np.array([number for number, _ in frames], dtype=np.int64),
                np.array([f[0] for _, f in frames], dtype=np.float64),
                np.array([self._code(f[1]) for _, f in frames], dtype=np.int32),
                np.array([f[2] for _, f in frames], dtype=np.uint32),
                np.array([len(f[3]) for _, f in frames], dtype=np.uint8), data)

    def _checked(self, pieces: list[tuple], bad: list[tuple[int, str]]) -> FrameBatch | None:
        """The chunk's frames in line order after the time rule, up to its first error (kept pending)."""
        width = max(p[5].shape[1] for p in pieces)
        lines = np.concatenate([p[0] for p in pieces])
        order = np.argsort(lines, kind="stable")
        lines = lines[order]
        read = np.concatenate([p[1] for p in pieces])[order]
        channels = np.concatenate([p[2] for p in pieces])[order]
        can_ids = np.concatenate([p[3] for p in pieces])[order]
        lengths = np.concatenate([p[4] for p in pieces])[order]
        data = np.concatenate([np.pad(p[5], ((0, 0), (0, width - p[5].shape[1]))) for p in pieces])[order]
        time = self.reader.time
        gap = time.max_gap
        previous = np.empty(len(read))  # the latest time before each frame: TimeCheck's ``last``
        if len(read):
            previous[0] = self.last
            np.maximum.accumulate(np.maximum(read[:-1], self.last), out=previous[1:])
        with np.errstate(invalid="ignore"):
            step = read - previous
            odd = ~((step >= 0.0) & (step <= gap))
            failed = odd & (~np.isfinite(read) | ((previous > -math.inf) & (np.abs(step) > gap)))
        time_stop = int(np.argmax(failed)) if failed.any() else None
        time_line = int(lines[time_stop]) if time_stop is not None else math.inf
        first_bad = bad[0] if bad and not self.reader.skip_bad_lines else None
        if first_bad is not None and first_bad[0] < time_line:
            end_line, error = first_bad[0], "bad"
        elif time_stop is not None:
            end_line, error = time_line, "time"
        else:
            end_line, error = math.inf, None
        stop = len(lines) if error is None else int(np.searchsorted(lines, end_line))
        back = np.flatnonzero(odd[:stop] & (previous[:stop] > -math.inf))
        if len(back):
            time.backwards += len(back)
            if time.first_backwards is None:
                time.first_backwards = int(lines[back[0]])
            time.max_backwards_s = max(time.max_backwards_s, float(np.max(-step[back])))
        stamps = np.maximum(read[:stop], previous[:stop])  # the clamp: never earlier than the frame before
        if stop:
            self.last = float(max(self.last, stamps[-1]))
        skipped = [b for b in bad if b[0] < end_line]
        if skipped or error is not None:
            at = (float(read[stop]), float(previous[stop]), int(lines[stop])) if error == "time" else None
            self._pending = self._failure(skipped, first_bad if error == "bad" else None, at)
        if not stop:
            return None
        return FrameBatch(stamps, channels[:stop], self.names, can_ids[:stop], lengths[:stop], data[:stop],
                          lines[:stop])

    def _failure(self, skipped: list[tuple[int, str]], bad: tuple[int, str] | None,
                 time_error: tuple[float, float, int] | None) -> Callable[[], None]:
        """What ends the chunk, in line order: the bad lines before its end (counted: they are skipped),
        then the bad line or the time error that ends it, if one does."""
        def fail() -> None:
            for number, problem in skipped:
                self.reader._bad(number, problem)
            if bad is not None:
                self.reader._bad(*bad)
            if time_error is not None:
                self.reader.time.odd(*time_error)

        return fail


def format_candump_line(frame: Frame, default_channel: str = "can0") -> str:
    """One candump ``-L`` line (with newline) for ``frame``, as ``sprint_canframe`` writes it.

    The timestamp has 6 decimals and 10 integer digits, like candump's
    ``(%010lu.%06lu)``. An int channel ``n`` is written ``can<n>``.

    :raises ValueError: a channel with whitespace, an id or payload that does not fit.
    """
    channel = frame.channel
    if channel is None or channel == "":
        channel = default_channel
    elif isinstance(channel, int):
        channel = f"can{channel}"
    else:
        check_channel_name(channel)
    return format_candump_stamp(frame.timestamp, channel) + format_frame_token(frame) + "\n"


def format_candump_stamp(timestamp: float, channel: str) -> str:
    """The start of a candump ``-L`` line up to its token: ``(0001436509052.249713) can0 `` (the
    channel as given: checked by the caller). Writers on a hot path format it once per instant."""
    return f"({timestamp:017.6f}) {channel} "


def format_frame_token(frame: Frame) -> str:
    """The ``<id>#<data>`` token of a candump ``-L`` line (see the module docstring's table).

    :raises ValueError: an id or payload that does not fit.
    """
    can_id, data = frame.arbitration_id, frame.data
    if frame.is_error:
        head = f"{CAN_ERR_FLAG | (can_id & _CAN_ERR_MASK):08X}#"
    elif frame.is_extended_id:
        head = f"{check_can_id(can_id, extended=True):08X}#"
    else:
        head = f"{check_can_id(can_id):03X}#"
    if frame.is_remote:
        body = f"R{len(data)}" if 0 < len(data) <= 8 else "R"
    elif frame.is_fd:
        flags = (CANFD_BRS if frame.bitrate_switch else 0) | (CANFD_ESI if frame.error_state_indicator else 0)
        body = f"#{flags:X}{data.hex().upper()}"
    else:
        if len(data) > 8:
            raise ValueError(f"classic CAN frame 0x{can_id:X} has {len(data)} data bytes (max 8)")
        body = data.hex().upper()
    return head + body


def parse_frame_token(token: str, timestamp: float = 0.0, channel: str | None = None) -> Frame:
    """The :class:`Frame` of one ``<id>#<data>`` token (the inverse of :func:`format_frame_token`).

    :raises ValueError: with the problem (no file or line).
    """
    try:
        can_id, data, ext, fd, remote, error, brs, esi = _parse_frame_token(token)
    except _Bad as problem:
        raise ValueError(str(problem)) from None
    return Frame(timestamp, channel, can_id, data, ext, fd, remote, error, brs, esi)


class MessageFormatter:
    """candump ``-L`` lines and tokens of :class:`can.Message` objects, for writers on a hot path.

    The same text as :func:`format_candump_line` of :meth:`Frame.from_message`
    (a property test checks it), at about a third of the cost for classic
    data frames: an id's head and a channel are checked once and cached, and
    no :class:`Frame` is built. Every other frame (FD, remote, error) goes the
    general way. ``timestamp_us`` is integer microseconds, so the stamp is exact.
    """

    __slots__ = ("_channels", "_heads", "default_channel")

    def __init__(self, default_channel: str = "can0") -> None:
        self.default_channel = default_channel
        self._heads: dict[int, str] = {}  # by id, CAN_EFF_FLAG set for 29-bit ids
        self._channels: dict[Any, str] = {}

    def token(self, msg: can.Message) -> str:
        """The ``<id>#<data>`` token. :raises ValueError: an id or payload that does not fit."""
        data = msg.data
        if msg.is_fd or msg.is_remote_frame or msg.is_error_frame or len(data) > 8:
            return format_frame_token(Frame.from_message(msg))
        key = msg.arbitration_id | CAN_EFF_FLAG if msg.is_extended_id else msg.arbitration_id
        head = self._heads.get(key)
        if head is None:
            extended = bool(msg.is_extended_id)
            head = self._heads[key] = format_frame_token(Frame(0.0, None, msg.arbitration_id, b"", extended))
        return head + data.hex().upper()

    def line(self, msg: can.Message, timestamp_us: int) -> str:
        """One line with newline, stamped ``timestamp_us`` (>= 0), on the message's channel (or the default)."""
        channel = self._channels.get(msg.channel)
        if channel is None:
            probe = Frame(0.0, msg.channel, 0, b"")
            channel = self._channels[msg.channel] = format_candump_line(probe, self.default_channel).split()[1]
        if timestamp_us < 0:
            raise ValueError(f"timestamp {timestamp_us} us is negative")
        # str slicing, not f"{s:010d}.{u:06d}": integer format specs cost three times as much here
        digits = str(timestamp_us).zfill(16)
        return f"({digits[:-6]}.{digits[-6:]}) {channel} {self.token(msg)}\n"


class CandumpWriter:
    """Writes candump ``-L`` lines; a python-can listener and a context manager.

    ``can.Notifier`` takes it as it takes a ``can.Listener`` (``__call__``, ``on_message_received``,
    ``stop``; no ``on_error``, so a bus error is raised, as ``can.Listener``'s default does); it does
    not subclass it, so that importing this module does not import python-can.

    Given a path it writes to a temporary file next to it and renames it over
    the target on :meth:`close`, so the target is either the old file or the
    complete new one, never half written. Leaving the ``with`` block by an
    exception (or calling :meth:`discard`) deletes the temporary file and keeps
    the target untouched. Given an open text file it writes there and never
    closes it.
    """

    def __init__(self, path_or_file: str | os.PathLike[str] | IO[str],
                 default_channel: str = "can0") -> None:
        """:raises OSError: the temporary file cannot be created."""
        self.default_channel = default_channel
        self._target: Path | None = None
        self._tmp_name: Path | None = None
        if isinstance(path_or_file, (str, os.PathLike)):
            self._target = Path(path_or_file)
            try:
                for self._tmp_name in temporary_names(self._target.parent, f".{self._target.name}."):
                    with contextlib.suppress(FileExistsError):  # held before the file exists
                        fd = os.open(self._tmp_name, NEW_FILE_FLAGS, 0o600)
                        break
                # made 0600; give the log the target's mode, or a log's usual 0644.
                try:
                    mode = self._target.stat().st_mode & 0o777
                except OSError:
                    mode = 0o644
                os.fchmod(fd, mode)
                self._file: IO[str] | None = io.open(fd, "w", encoding="ascii", newline="\n")
            except BaseException as error:  # an error or an interrupt: no temporary file left behind
                if self._tmp_name is not None:
                    with contextlib.suppress(OSError):
                        os.unlink(self._tmp_name)
                    self._tmp_name = None
                mapped = output_error(error, self._target, [self._target.parent])
                if mapped is None:
                    raise
                raise mapped from error
        else:
            self._file = path_or_file

    def __enter__(self) -> CandumpWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if exc is None:
            self.close()
            return
        self.discard()
        if self._target is not None:
            mapped = output_error(exc, self._target, [self._target.parent])
            if mapped is not None:
                raise mapped from exc

    def write(self, frame: Frame) -> None:
        """Append one frame. :raises ValueError: closed writer or a frame that cannot be written."""
        if self._file is None:
            raise ValueError("CandumpWriter is closed")
        self._file.write(format_candump_line(frame, self.default_channel))

    def on_message_received(self, msg: can.Message) -> None:
        """python-can Listener hook: write ``msg``."""
        self.write(Frame.from_message(msg))

    def __call__(self, msg: can.Message) -> None:
        """What ``can.Notifier`` calls: same as :meth:`on_message_received`."""
        self.on_message_received(msg)

    def stop(self) -> None:
        """python-can Listener hook: same as :meth:`close`."""
        self.close()

    def close(self) -> None:
        """Finish: flush and, for a path, atomically move the file into place (idempotent)."""
        file, self._file = self._file, None
        if file is None:
            return
        if self._tmp_name is None:
            file.flush()
            return
        try:
            file.flush()
            os.fsync(file.fileno())
            file.close()
            os.replace(self._tmp_name, self._target)  # type: ignore[arg-type]
        except BaseException as error:
            with contextlib.suppress(OSError):
                file.close()
            with contextlib.suppress(OSError):
                os.unlink(self._tmp_name)
            mapped = output_error(error, self._target, [self._tmp_name])  # type: ignore[arg-type]
            if mapped is not None:
                raise mapped from error
            raise
        finally:
            self._tmp_name = None

    def discard(self) -> None:
        """Abandon the output: for a path, delete the temporary file and leave the target alone."""
        file, self._file = self._file, None
        if file is None:
            return
        if self._tmp_name is not None:
            with contextlib.suppress(OSError):  # the buffer may not flush onto a full disk
                file.close()
            with contextlib.suppress(OSError):
                os.unlink(self._tmp_name)
            self._tmp_name = None


class PythonCanLogReader:
    """Any format python-can reads (asc, blf, csv, trc, mf4, db, ...), yielding :class:`Frame`.

    An exception from python-can's reader becomes :class:`LogFormatError`; python-can
    does not report line numbers, so the problem says how many frames were read
    before it. Before reading, the file is checked for what python-can would pass
    over silently: a BLF shorter than its header says, or a text log (asc, trc, csv)
    whose last line is cut (no newline at the end, and for asc no ``End TriggerBlock``);
    either is an error, or with ``skip_bad_lines`` a counted bad line and a warning.
    Time is checked as by :class:`CandumpReader`, by frame number.
    """

    def __init__(self, path: str | os.PathLike[str], skip_bad_lines: bool = False,
                 max_time_gap: float | None = MAX_TIME_GAP_S, **kwargs: Any) -> None:
        """:raises FileError: the file cannot be opened. :raises LogFormatError: not a log of its format."""
        self.path = Path(path)
        self.bad_lines = 0
        self.time = TimeCheck(str(self.path), max_time_gap, unit="frame")
        open_input(self.path).close()  # missing, a folder, no permission: FileError
        problem = _incomplete(self.path)
        if problem is not None:
            if not skip_bad_lines:
                raise LogFormatError(str(self.path), None, problem)
            self.bad_lines = 1
            log.warning("%s: %s; reading what is there", self.path, problem)
        import can

        try:
            self._reader = can.LogReader(self.path, **kwargs)
        except OSError as error:
            raise FileError(str(self.path), f"cannot read: {describe(error)}") from error
        except Exception as error:  # python-can's readers raise many unrelated types on garbage
            raise LogFormatError(str(self.path), None, f"not a readable {self.path.suffix or 'log'} file: "
                                 f"{type(error).__name__}: {error or 'no details'}") from error

    def __enter__(self) -> PythonCanLogReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the underlying reader."""
        self._reader.stop()

    def __iter__(self) -> Iterator[Frame]:
        from_message = Frame.from_message
        odd, gap, last = self.time.odd, self.time.max_gap, -math.inf
        count = 0
        try:
            for msg in self._reader:
                frame = from_message(msg)
                count += 1
                timestamp = frame.timestamp
                if not 0.0 <= timestamp - last <= gap:
                    timestamp = odd(timestamp, last, count)
                    if timestamp != frame.timestamp:
                        frame = frame._replace(timestamp=timestamp)
                last = timestamp
                yield frame
        except DbwError:
            raise
        except OSError as error:
            raise FileError(str(self.path), f"cannot read after {count} frames: {describe(error)}") from error
        except Exception as error:  # python-can's readers raise many unrelated types on garbage
            raise LogFormatError(str(self.path), None, f"{type(self._reader).__name__} failed after "
                                 f"{count} frames: {type(error).__name__}: {error}") from error
        self.time.warn()


#: Text formats python-can reads whose cut last line it would drop or shorten without a word.
_TEXT_SUFFIXES = (".asc", ".trc", ".csv")


def _incomplete(path: Path) -> str | None:
    """What makes ``path`` an incomplete log python-can would read without complaint, or None."""
    suffix = path.suffix.lower()
    if suffix == ".blf":
        from can.io.blf import FILE_HEADER_STRUCT

        with open_input(path) as handle:
            head = handle.read(FILE_HEADER_STRUCT.size)
            size = os.fstat(handle.fileno()).st_size
        if len(head) < FILE_HEADER_STRUCT.size:
            return f"not a BLF file: {size} bytes, shorter than a BLF header ({FILE_HEADER_STRUCT.size})"
        header = FILE_HEADER_STRUCT.unpack(head)
        if header[0] != b"LOGG":
            return f"not a BLF file: it starts with {head[:4]!r}, not b'LOGG'"
        expected = header[10]
        if expected > size:
            return (f"truncated: the BLF header says {expected} bytes and {header[12]} objects, the file "
                    f"has {size} bytes: the objects after byte {size} are missing")
        return None
    if suffix in _TEXT_SUFFIXES:
        with open_input(path) as handle:
            size = os.fstat(handle.fileno()).st_size
            if size == 0:
                return None
            handle.seek(max(0, size - 4096))
            tail = handle.read()
        if tail.endswith(b"\n"):
            return None
        last = tail.rsplit(b"\n", 1)[-1]
        if suffix == ".asc" and last.strip() == b"End TriggerBlock":
            return None
        with open_input(path) as handle:
            lines = sum(chunk.count(b"\n") for chunk in iter(lambda: handle.read(1 << 20), b"")) + 1
        return (f"truncated: line {lines} ends without a newline, the file is cut inside it "
                f"({last[:60].decode('latin-1')!r}); its frame is not read")
    return None


def _python_can_suffixes() -> tuple[str, ...]:
    from can.io.player import MESSAGE_READERS
    return tuple(s for s in MESSAGE_READERS if s not in CANDUMP_SUFFIXES)


def supported_suffixes() -> tuple[str, ...]:
    """Every suffix :func:`open_log` knows (each may also end in ``.gz``)."""
    return CANDUMP_SUFFIXES + _python_can_suffixes()


def _looks_like_candump(path: Path) -> bool:
    file = _open_binary(path)
    try:
        for line in file:
            if line.strip():
                try:
                    return _parse_line(line.decode("ascii")) is not None
                except (_Bad, UnicodeDecodeError):
                    return False
    except _STREAM_ERRORS as error:
        raise _stream_error(path, 1, error) from error
    finally:
        _close(file)
    return False


def open_log(path: str | os.PathLike[str], skip_bad_lines: bool = False,
             max_time_gap: float | None = MAX_TIME_GAP_S, **kwargs: Any) -> LogSource:
    """Open a CAN log by its suffix: candump ``-L`` through :class:`CandumpReader`, every
    other python-can format through :class:`PythonCanLogReader`; both yield :class:`Frame`.

    A file with another suffix is read as candump when its first line is one. The one
    place every command opens a log: see the module docstring for the checks.
    ``skip_bad_lines``: malformed candump lines and a cut last frame are counted and
    skipped instead of raising. ``max_time_gap``: the largest step between neighbouring
    frames [s] (None: no limit). ``kwargs`` go to python-can's reader.

    :raises FileError: the file is missing, a folder or unreadable.
    :raises LogFormatError: unknown suffix and not candump (lists the supported suffixes),
        or a file that is not a log of its format, or truncated.
    """
    path = Path(path)
    open_input(path).close()  # missing, a folder, no permission: one FileError naming it
    suffixes = [s.lower() for s in path.suffixes]
    if suffixes and suffixes[-1] == ".gz":
        suffixes.pop()
    suffix = suffixes[-1] if suffixes else ""
    if suffix in CANDUMP_SUFFIXES:
        return CandumpReader(path, skip_bad_lines=skip_bad_lines, max_time_gap=max_time_gap)
    if suffix in _python_can_suffixes():
        return PythonCanLogReader(path, skip_bad_lines=skip_bad_lines, max_time_gap=max_time_gap, **kwargs)
    if _looks_like_candump(path):
        return CandumpReader(path, skip_bad_lines=skip_bad_lines, max_time_gap=max_time_gap)
    known = ", ".join(supported_suffixes())
    raise LogFormatError(str(path), 1, f"unknown log format {suffix or '(no suffix)'!r} and not "
                         f"a candump -L file; supported suffixes: {known} (optionally + .gz)")


def merge_logs(paths: Iterable[str | os.PathLike[str]], skip_bad_lines: bool = False,
               max_time_gap: float | None = MAX_TIME_GAP_S) -> Iterator[Frame]:
    """Frames of several logs in timestamp order (streaming, one frame per log in memory).

    Each log is in time order after the readers' time rule; equal timestamps keep the order of ``paths``.
    """
    with contextlib.ExitStack() as stack:
        sources = [stack.enter_context(open_log(p, skip_bad_lines=skip_bad_lines, max_time_gap=max_time_gap))
                   for p in paths]
        yield from heapq.merge(*sources, key=attrgetter("timestamp"))
