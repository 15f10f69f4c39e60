"""Logs -> decoded frames as one CSV table: the receive path (:mod:`dbw_bridge.inputs`) in its batch
form, for ``dbw-bridge decode`` and ``replay --decode-only``.

One table format (``decode_header``): one row per frame of a decoded message, in log order::

    timestamp,channel,message,e2e,<column>,<column>,...

``timestamp`` with 6 decimals (as candump writes it), ``e2e`` the frame's status (an
:class:`~dbw_bridge.e2e.E2EStatus` name, or ``NO_PAGE`` for a multiplexer value without a page),
then one column per reading: the config's roles (SI units, ``%.9g``; flags 0/1; enums as the
bridge's names) or, decoding a DBC's messages, ``MESSAGE.SIGNAL`` (integers as integers, other
numbers as Python's shortest exact ``repr``). A row fills the columns its message (and page)
carries; a rejected frame leaves them empty.

Speed: a frame's text after its timestamp and channel depends only on its status and payload,
so it is formatted once per distinct ``(status, length, payload)`` of a batch (real buses repeat
payloads a lot); values come from :meth:`~dbw_bridge.inputs.RxBatch.receive`, whole arrays at a time.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbw_bridge.canlog import FrameBatch
from dbw_bridge.inputs import STATUS_NAMES, RoleReading, RxBatch, RxColumns, RxMessage

__all__ = ["BatchReceive", "DecodeTable", "MessagePart", "decode_header", "receive_batch", "role_table", "signal_table"]


_number: Callable[[Any], str] = "%.9g".__mod__  # a C-level call per value (the most common column kind)


def _flag(value: Any) -> str:
    return "nan" if value != value else "%d" % value  # NaN: a flag on an IEEE float signal


def _signal(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return "%d" % value


_FORMATS: dict[str, Callable[[Any], str]] = {"number": _number, "flag": _flag, "enum": str, "signal": _signal}


def decode_header(columns: Sequence[str]) -> str:
    """The table's header line (with newline)."""
    return ",".join(("timestamp", "channel", "message", "e2e", *columns)) + "\n"


@dataclass(slots=True)
class MessagePart:
    """The rows of one message in one :class:`FrameBatch` (``rows``: indices) and what it received."""

    rx: RxMessage
    rows: np.ndarray
    columns: RxColumns


@dataclass
class _Receiver:
    rx: RxMessage
    batch: RxBatch
    counts: np.ndarray  # frames per status code


@dataclass
class BatchReceive:
    """The receive path over batches of a log: ``rx`` keyed by can_id (CAN_EFF_FLAG on 29-bit ids)."""

    rx: Mapping[int, RxMessage]
    others: dict[int, int] = field(default_factory=dict)  #: frames per can_id of the other ids
    _receivers: dict[int, _Receiver] = field(init=False)

    def __post_init__(self) -> None:
        self._receivers = {cid: _Receiver(rx, rx.batch(), np.zeros(len(STATUS_NAMES), dtype=np.int64))
                           for cid, rx in self.rx.items()}

    def __call__(self, batch: FrameBatch) -> list[MessagePart]:
        """Check, decode and read every frame of ``batch`` of the messages in ``rx`` (in bus order per message)."""
        ids = batch.can_ids
        order = np.argsort(ids, kind="stable")  # the rows of each id, in bus order
        present, first, sizes = np.unique(ids[order], return_index=True, return_counts=True)
        parts = []
        for cid, start, size in zip(present.tolist(), first.tolist(), sizes.tolist()):
            receiver = self._receivers.get(cid)
            if receiver is None:
                self.others[cid] = self.others.get(cid, 0) + size
                continue
            rows = order[start:start + size]
            columns = receiver.batch.receive(batch.data[rows], batch.lengths[rows])
            receiver.counts += np.bincount(columns.status, minlength=len(STATUS_NAMES))
            parts.append(MessagePart(receiver.rx, rows, columns))
        return parts

    def counts(self) -> dict[str, dict[str, int]]:
        """Frames per status name of each message that had frames: ``{message: {status: n}}``."""
        result: dict[str, dict[str, int]] = {}
        for receiver in self._receivers.values():
            for code, n in enumerate(receiver.counts.tolist()):
                if n:
                    result.setdefault(receiver.rx.name, {})[STATUS_NAMES[code]] = n
        return result

    def frames_per_id(self) -> dict[int, int]:
        """Frames per can_id: the messages' and the others'."""
        result = dict(self.others)
        for cid, receiver in self._receivers.items():
            total = int(receiver.counts.sum())
            if total:
                result[cid] = total
        return result


def receive_batch(rx: Mapping[int, RxMessage]) -> BatchReceive:
    """A :class:`BatchReceive` of ``rx`` (keyed by frame id; the keys get CAN_EFF_FLAG for 29-bit messages)."""
    return BatchReceive({m.can_id: m for m in rx.values()})


class DecodeTable:
    """Formats the rows of a :class:`BatchReceive`'s parts. ``place(rx, reading)``: the reading's column
    (None: not written).

    Each distinct value of a column is formatted once per batch, and the lines are put together with
    one gather over all their bytes (:func:`_gather`): the text is the cost of a decode that is otherwise
    vectorised (``tools/bench_replay``). A line is a few pieces: its timestamp, ``,channel,MESSAGE,STATUS``
    and one piece per column its message fills, each carrying the commas of the empty columns after
    it (the pieces per line, not the columns of the table, set the cost).
    """

    def __init__(self, columns: Sequence[str], place: Callable[[RxMessage, RoleReading], int | None]) -> None:
        self.columns = tuple(columns)
        self.header = decode_header(self.columns)
        self._place = place
        self._plans: dict[str, _Plan] = {}

    def _plan(self, rx: RxMessage) -> _Plan:
        plan = self._plans.get(rx.name)
        if plan is None:
            found: dict[int, tuple[str, Callable[[Any], str]]] = {}
            for reading in rx.readings:
                at = self._place(rx, reading)
                if at is not None:
                    found[at] = (reading.role, _FORMATS[reading.kind])
            filled = sorted(found)
            ends = filled[1:] + [len(self.columns)]
            # after column c: the commas of the empty columns up to the next filled one (or the line's end)
            cells = tuple((found[c][0], found[c][1], "," * (e - c - 1) + ("\n" if e == len(self.columns) else ""))
                          for c, e in zip(filled, ends))
            lead = "," * (filled[0] if filled else len(self.columns)) + ("" if filled else "\n")
            plan = self._plans[rx.name] = _Plan(tuple(f"{rx.name},{name}{lead}" for name in STATUS_NAMES), cells)
        return plan

    def text(self, batch: FrameBatch, parts: Sequence[MessagePart]) -> str:
        """The lines (each with newline) of the rows of ``parts``, in ``batch`` order."""
        if not parts:
            return ""
        index = np.sort(np.concatenate([part.rows for part in parts]))
        n = len(index)
        at = np.empty(len(batch), dtype=np.intp)  # batch row -> line
        at[index] = np.arange(n)
        stamp_text, stamp_starts, stamp_lengths = _stamps(batch.timestamps[index])
        channels = batch.channels[index]
        names = batch.channel_names
        counts = np.empty(n, dtype=np.int64)  # pieces per line
        planned = []
        for part in parts:
            plan = self._plan(part.rx)
            lines = at[part.rows]
            heads = [f",{name},{head}" for name in names for head in plan.heads]
            pieces = [_table_piece(heads, channels[lines].astype(np.intp) * len(plan.heads) + part.columns.status)]
            accepted = part.columns.accepted
            for role, fmt, tail in plan.cells:
                here = accepted & part.columns.present[role]
                codes = np.zeros(len(lines), dtype=np.intp)
                texts = [""]  # an empty cell
                if here.any():
                    distinct, inverse = _distinct(part.columns.data[role][here], fmt)
                    codes[here] = 1 + inverse
                    texts += distinct
                pieces.append(_table_piece(texts, codes, ",", tail))
            counts[lines] = 1 + len(pieces)
            planned.append((lines, pieces))
        first = np.cumsum(counts) - counts  # the line's first piece
        total = int(first[-1] + counts[-1])
        starts = np.empty(total, dtype=np.int64)
        lengths = np.empty(total, dtype=np.int64)
        starts[first], lengths[first] = stamp_starts, stamp_lengths
        buffers, base = [stamp_text], len(stamp_text)
        for lines, pieces in planned:
            slots = first[lines]
            for k, (text, piece_starts, piece_lengths) in enumerate(pieces, 1):
                starts[slots + k] = piece_starts + base
                lengths[slots + k] = piece_lengths
                buffers.append(text)
                base += len(text)
        return _gather(b"".join(buffers), starts, lengths).decode("utf-8")


@dataclass(frozen=True, slots=True)
class _Plan:
    """One message's line pieces: ``MESSAGE,STATUS`` (+ the commas of empty leading columns) per status
    code, and per filled column (in column order) its role, format and the text after its value."""

    heads: tuple[str, ...]
    cells: tuple[tuple[str, Callable[[Any], str], str], ...]


def _distinct(values: np.ndarray, fmt: Callable[[Any], str]) -> tuple[list[str], np.ndarray]:
    """The texts of the distinct values (floats by bit pattern: -0.0 is not 0.0) and each value's index."""
    if values.dtype.kind == "f":
        unique, inverse = np.unique(values.view(f"i{values.dtype.itemsize}"), return_inverse=True)
        distinct = unique.view(values.dtype).tolist()  # no return_index: a quicksort, not a stable sort
    elif values.dtype == object and fmt is str:  # enum names: C-level strings sort faster than a dict
        unique, inverse = np.unique(values.astype(str), return_inverse=True)
        distinct = unique.tolist()
    elif values.dtype == object:  # Python ints beyond 64 bits
        seen: dict[Any, int] = {}
        inverse = np.fromiter((seen.setdefault((type(v), v), len(seen)) for v in values.tolist()),
                              dtype=np.intp, count=len(values))
        distinct = [v for _, v in seen]
    else:
        unique, inverse = np.unique(values, return_inverse=True)
        distinct = unique.tolist()
    return list(map(fmt, distinct)), inverse.reshape(-1)


_Piece = tuple[bytes, np.ndarray, np.ndarray]  # a buffer, and per line the start and length of its text


def _table_piece(texts: Sequence[str], codes: np.ndarray, prefix: str = "", suffix: str = "") -> _Piece:
    """Per line the text ``prefix + texts[code] + suffix`` (``prefix``, ``suffix``: ASCII)."""
    joined = prefix + (suffix + prefix).join(texts) + suffix if texts else ""
    buffer = joined.encode("utf-8")
    if len(buffer) == len(joined):  # ASCII (numbers, the usual names): a character is a byte
        lengths = np.fromiter(map(len, texts), dtype=np.int64, count=len(texts)) + (len(prefix) + len(suffix))
    else:
        encoded = [(prefix + t + suffix).encode("utf-8") for t in texts]
        lengths = np.fromiter(map(len, encoded), dtype=np.int64, count=len(encoded))
        buffer = b"".join(encoded)
    starts = np.cumsum(lengths) - lengths
    return buffer, starts[codes], lengths[codes]


#: 10**1 .. 10**15: the digits of a whole number of seconds are one more than the powers it reaches.
_TEN = 10 ** np.arange(1, 16, dtype=np.int64)
_k = np.arange(10_000, dtype=np.int64)
#: The four ASCII digits of 0..9999, a row each: a number's text is a gather of 4-digit groups
#: (one divmod per group instead of one per digit: _stamps 3x faster, ``tools/bench_replay``).
_DIGITS4 = (48 + (_k[:, None] // np.array([1000, 100, 10, 1])) % 10).astype(np.uint8)
del _k


def _stamps(t: np.ndarray) -> _Piece:
    """Per line ``f"{t:.6f}"``: whole-array digits for times in [0, 1e15), Python's formatting for the
    rare others and for those within 1e-6 us of a rounding tie (the float product's error is far smaller)."""
    n = len(t)
    ok = np.isfinite(t) & ~np.signbit(t) & (t < 1e15)
    safe = np.where(ok, t, 0.0)
    seconds = np.floor(safe)
    micro_f = (safe - seconds) * 1e6  # safe - seconds is exact
    ok &= np.abs(micro_f - np.floor(micro_f) - 0.5) > 1e-6
    micro = np.rint(micro_f).astype(np.int64)
    carry = micro >= 1_000_000
    whole = seconds.astype(np.int64) + carry
    micro[carry] -= 1_000_000
    digits = 1 + np.searchsorted(_TEN, whole, side="right")
    groups = -(-int(digits.max()) // 4) if n else 1  # 4-digit groups of the whole seconds: as the largest needs
    dot = 4 * groups
    text = np.empty((n, dot + 7), dtype=np.uint8)
    rest = whole
    for g in range(groups - 1, -1, -1):
        rest, low = np.divmod(rest, 10_000)
        text[:, 4 * g:4 * g + 4] = _DIGITS4[low]
    text[:, dot] = 46
    high, low = np.divmod(micro, 10_000)
    text[:, dot + 1:dot + 3] = _DIGITS4[high, 2:]
    text[:, dot + 3:] = _DIGITS4[low]
    starts = np.arange(n, dtype=np.int64) * (dot + 7) + dot - digits
    lengths = digits + 7
    buffer = text.tobytes()
    odd = np.flatnonzero(~ok)
    if len(odd):
        extra = [f"{v:.6f}".encode("ascii") for v in t[odd].tolist()]
        sizes = np.fromiter(map(len, extra), dtype=np.int64, count=len(extra))
        starts[odd] = len(buffer) + np.cumsum(sizes) - sizes
        lengths[odd] = sizes
        buffer += b"".join(extra)
    return buffer, starts, lengths


def _gather(buffer: bytes, starts: np.ndarray, lengths: np.ndarray) -> bytes:
    """The texts ``buffer[starts[i]:starts[i] + lengths[i]]`` one after the other, with one gather."""
    total = int(lengths.sum())
    ends = np.cumsum(lengths)
    kind = np.int32 if total + len(buffer) < 2**31 else np.int64  # half the index memory
    source = np.arange(total, dtype=kind) + np.repeat((starts - (ends - lengths)).astype(kind), lengths)
    return np.frombuffer(buffer, dtype=np.uint8)[source].tobytes()


def role_table(columns: Sequence[str]) -> DecodeTable:
    """The table of a config's roles: one column per role, in ``columns`` order."""
    where = {role: i for i, role in enumerate(columns)}
    return DecodeTable(columns, lambda rx, reading: where.get(reading.role))


def signal_table(messages: Sequence[RxMessage]) -> DecodeTable:
    """The table of DBC signals: ``MESSAGE.SIGNAL`` columns, message by message."""
    columns = [f"{rx.name}.{r.role}" for rx in messages for r in rx.readings]
    where = {column: i for i, column in enumerate(columns)}
    return DecodeTable(columns, lambda rx, reading: where.get(f"{rx.name}.{reading.role}"))

