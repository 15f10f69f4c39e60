"""DBC codec: a DBC file compiled, once at load, into fast per-message functions.

cantools parses the DBC (strict by default) and is not used after that. For
every message the codec builds a frozen :class:`MessageLayout` and generates
the Python source of one decode and one encode function made of integer
operations only: one ``int.from_bytes`` per frame, then shifts and masks, sign
extension by arithmetic, and scaling with the same expressions cantools uses,
so the values are bit-identical to ``cantools`` (with ``decode_choices=False``).
The source is compiled once; a frame then costs one dict lookup and one call.

>>> codec = DbcCodec.from_file("dbc/dbw_reference.dbc")
>>> codec.decode(0x101, bytes.fromhex("0300000000000500"))
{'GEAR_STATE': 3, 'COUNTER': 5, 'CHECKSUM': 0}
>>> codec.encode("GEAR_RPT", {"GEAR_STATE": 3, "COUNTER": 5, "CHECKSUM": 0}).hex()
'0300000000000500'

Float (IEEE) signals, multiplexed and container messages are refused at load
with a :class:`~dbw_bridge.errors.DbcError`; ``messages=`` selects the others.
"""

from __future__ import annotations

import difflib
import linecache
import logging
import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

from dbw_bridge.errors import DbcError, DbwError, DecodeError, EncodeError

__all__ = [
    "DbcCodec",
    "Decoder",
    "Encoder",
    "MessageLayout",
    "SignalLayout",
    "UnknownNameError",
]

log = logging.getLogger(__name__)

ByteOrder = Literal["little_endian", "big_endian"]
Decoder = Callable[[bytes], dict[str, float | int]]
Encoder = Callable[[Mapping[str, float | int]], bytes]

#: Relative slack on the range check, in units of the signal's scale: the same
#: tolerance cantools' strict encode allows, so that e.g. 655.35 with scale
#: 0.01 is in range despite binary floating point.
RANGE_TOLERANCE = 1e-6

_MAX_SIGNAL_BITS = 64
_MAX_MESSAGE_BYTES = 64


class UnknownNameError(DbwError, KeyError):
    """A message or signal name (or frame id) that the codec does not hold."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _did_you_mean(name: str, candidates: Iterable[str]) -> str:
    close = difflib.get_close_matches(name, list(candidates), n=3, cutoff=0.6)
    return f"; did you mean {', '.join(close)}?" if close else ""


def _frame_id_text(frame_id: int) -> str:
    return f"0x{frame_id:x} ({frame_id})"


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """One signal of a message: where its bits are and how raw maps to physical."""

    name: str
    start: int
    length: int
    byte_order: ByteOrder
    is_signed: bool
    scale: float
    offset: float
    minimum: float | None
    maximum: float | None
    unit: str
    choices: Mapping[int, str] | None = field(hash=False)

    @property
    def raw_minimum(self) -> int:
        """Smallest raw value the bit field can hold."""
        return -(1 << (self.length - 1)) if self.is_signed else 0

    @property
    def raw_maximum(self) -> int:
        """Largest raw value the bit field can hold."""
        return (1 << (self.length - 1)) - 1 if self.is_signed else (1 << self.length) - 1


@dataclass(frozen=True, slots=True)
class MessageLayout:
    """One message: identity, timing and its signals (frozen)."""

    name: str
    frame_id: int
    is_extended_frame: bool
    is_fd: bool
    length: int
    cycle_time: float | None
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    signals: tuple[SignalLayout, ...]
    _by_name: Mapping[str, SignalLayout] = field(repr=False, compare=False)

    @property
    def signal_names(self) -> tuple[str, ...]:
        """Names of the signals, in DBC order."""
        return tuple(s.name for s in self.signals)

    def signal(self, name: str) -> SignalLayout:
        """The signal called ``name``; :class:`UnknownNameError` (a KeyError) if absent."""
        try:
            return self._by_name[name]
        except KeyError:
            raise UnknownNameError(
                f"message {self.name} has no signal {name!r}"
                f"{_did_you_mean(name, self._by_name)}"
            ) from None


# --------------------------------------------------------------------------
# Compilation: layout -> Python source -> functions
# --------------------------------------------------------------------------

_Conversion = Literal["identity", "integer", "float"]


def _conversion_kind(scale: float, offset: float) -> _Conversion:
    """Classify scale/offset the way cantools does, so arithmetic and types match."""
    if scale == 1 and offset == 0:
        return "identity"
    if float(scale).is_integer() and float(offset).is_integer():
        return "integer"
    return "float"


@dataclass(frozen=True, slots=True)
class _Compiled:
    """What the codec keeps per message: layout, generated functions, source."""

    layout: MessageLayout
    decode: Decoder
    encode: Encoder
    source: str


class _Reject(Exception):
    """Internal: the fast encode path saw a bad value; the slow path explains it."""


def _network_msb(signal: SignalLayout) -> int:
    """Big-endian start bit (DBC sawtooth numbering) to network bit number."""
    return 8 * (signal.start // 8) + 7 - signal.start % 8


def _bit_positions(signal: SignalLayout, length: int) -> range | list[int]:
    """The signal's bits as little-endian bit numbers of the payload (for overlap checks)."""
    if signal.byte_order == "little_endian":
        return range(signal.start, signal.start + signal.length)
    total = 8 * length
    lsb = total - _network_msb(signal) - signal.length
    # bit k of the big-endian integer is payload bit 8*(n-1-k//8) + k%8
    return [8 * (length - 1 - k // 8) + k % 8 for k in range(lsb, lsb + signal.length)]


def _shift(signal: SignalLayout, length: int) -> int:
    """Position of the signal's least significant bit in the frame integer.

    Little-endian signals index ``int.from_bytes(data, "little")``, big-endian
    ones ``int.from_bytes(data, "big")``.
    """
    if signal.byte_order == "little_endian":
        return signal.start
    return 8 * length - _network_msb(signal) - signal.length


def _num(value: float) -> str:
    """A literal that evaluates to exactly ``value`` (repr round-trips floats)."""
    return repr(value)


def _decode_expr(signal: SignalLayout, word: str, length: int) -> str:
    shift = _shift(signal, length)
    mask = (1 << signal.length) - 1
    raw = word if shift == 0 else f"({word} >> {shift})"
    if shift + signal.length < 8 * length:
        raw = f"({raw} & {mask})"
    if signal.is_signed:
        sign = 1 << (signal.length - 1)
        raw = f"(({raw} ^ {sign}) - {sign})"
    kind = _conversion_kind(signal.scale, signal.offset)
    if kind == "identity":
        return raw
    if kind == "integer":
        scale, offset = int(signal.scale), int(signal.offset)
        expr = raw if scale == 1 else f"{raw} * {scale}"
        return expr if offset == 0 else f"{expr} + {offset}"
    expr = f"{raw} * {_num(signal.scale)}"
    if signal.offset == 0 and signal.scale > 0:
        return expr  # adding 0 changes nothing here (no -0.0 can arise)
    return f"{expr} + {_num(signal.offset)}"


def _range_bounds(signal: SignalLayout) -> tuple[float | None, float | None]:
    """Physical bounds with cantools' tolerance, exactly as the check compares them."""
    tolerance = abs(signal.scale) * RANGE_TOLERANCE
    low = None if signal.minimum is None else signal.minimum - tolerance
    high = None if signal.maximum is None else signal.maximum + tolerance
    return low, high


def _to_raw(signal: SignalLayout, value: float) -> int:
    """Physical to raw, with cantools' rounding (slow path and load-time checks)."""
    kind = _conversion_kind(signal.scale, signal.offset)
    if kind == "identity":
        return round(value)
    if kind == "integer":
        scale, offset = int(signal.scale), int(signal.offset)
        shifted = value - offset
        quotient, remainder = divmod(shifted, scale)
        return round(quotient if remainder == 0 else shifted / scale)
    return round((value - signal.offset) / signal.scale)


def _needs_raw_check(signal: SignalLayout) -> bool:
    """False when the physical range check already keeps raw inside the bit field.

    Float division and ``round`` are monotone, so the raw values of the two
    bounds bracket the raw value of every accepted input.
    """
    low, high = _range_bounds(signal)
    if low is None or high is None or _conversion_kind(signal.scale, signal.offset) == "integer":
        return True
    if not (math.isfinite(low) and math.isfinite(high)):
        return True
    ends = (_to_raw(signal, low), _to_raw(signal, high))
    return not all(signal.raw_minimum <= r <= signal.raw_maximum for r in ends)


def _encode_lines(index: int, signal: SignalLayout) -> list[str]:
    x, r = f"x{index}", f"r{index}"
    lines = [f"{x} = values[{signal.name!r}]"]
    low, high = _range_bounds(signal)
    if low is not None and high is not None:
        lines.append(f"if not ({_num(low)} <= {x} <= {_num(high)}): raise _Reject")
    elif low is not None:
        lines.append(f"if not ({_num(low)} <= {x}): raise _Reject")
    elif high is not None:
        lines.append(f"if not ({x} <= {_num(high)}): raise _Reject")
    kind = _conversion_kind(signal.scale, signal.offset)
    if kind == "identity":
        lines.append(f"{r} = round({x})")
    elif kind == "integer":
        scale, offset = int(signal.scale), int(signal.offset)
        shifted = x if offset == 0 else f"({x} - {offset})"
        if scale == 1:
            lines.append(f"{r} = round({shifted})")
        else:
            lines.append(f"{r} = {shifted}")
            lines.append(f"q, m = divmod({r}, {scale})")
            lines.append(f"{r} = round(q if m == 0 else {r} / {scale})")
    else:
        shifted = x if signal.offset == 0 else f"({x} - {_num(signal.offset)})"
        lines.append(f"{r} = round({shifted} / {_num(signal.scale)})")
    if _needs_raw_check(signal):
        lines.append(
            f"if not ({signal.raw_minimum} <= {r} <= {signal.raw_maximum}): raise _Reject"
        )
    return lines


def _placed(index: int, signal: SignalLayout, length: int) -> str:
    r = f"r{index}"
    if signal.is_signed:
        r = f"({r} & {(1 << signal.length) - 1})"
    shift = _shift(signal, length)
    return r if shift == 0 else f"({r} << {shift})"


def _generate_source(layout: MessageLayout, ident: str) -> str:
    """Python source of ``decode_<ident>(data)`` and ``encode_<ident>(values)``."""
    n = layout.length
    little = [s for s in layout.signals if s.byte_order == "little_endian"]
    big = [s for s in layout.signals if s.byte_order == "big_endian"]
    out = [f"def decode_{ident}(data, _fb=int.from_bytes):"]
    out.append(f"    if len(data) != {n}:")
    out.append("        data = _fit(data)")
    if little:
        out.append("    le = _fb(data, 'little')")
    if big:
        out.append("    be = _fb(data, 'big')")
    items = [
        f"        {s.name!r}: "
        f"{_decode_expr(s, 'le' if s.byte_order == 'little_endian' else 'be', n)},"
        for s in layout.signals
    ]
    out.append("    return {" if items else "    return {}")
    if items:
        out.extend(items)
        out.append("    }")
    out.append("")
    out.append(f"def encode_{ident}(values, _fb=int.from_bytes, round=round, divmod=divmod):")
    if not layout.signals:
        out.append("    if values: _explain(values, None)")
        out.append(f"    return {bytes(n)!r}")
    else:
        out.append("    try:")
        out.append(f"        if len(values) != {len(layout.signals)}: raise _Reject")
        for i, signal in enumerate(layout.signals):
            out.extend(f"        {line}" for line in _encode_lines(i, signal))
        le_word = " | ".join(
            _placed(layout.signals.index(s), s, n) for s in little
        )
        be_word = " | ".join(_placed(layout.signals.index(s), s, n) for s in big)
        if little and big:
            expr = (
                f"(({le_word}) | _fb(({be_word}).to_bytes({n}, 'big'), 'little'))"
                f".to_bytes({n}, 'little')"
            )
        elif big:
            expr = f"({be_word}).to_bytes({n}, 'big')"
        else:
            expr = f"({le_word}).to_bytes({n}, 'little')"
        out.append(f"        return {expr}")
        out.append("    except Exception as error:")
        out.append("        _explain(values, error)")
        out.append("        raise")
    out.append("")
    return "\n".join(out)


def _describe_value(value: object) -> str:
    return repr(value)


def _make_explain(layout: MessageLayout) -> Callable[[Any, BaseException | None], None]:
    """The slow path behind a rejected encode: find the first bad input, name it."""

    def explain(values: Any, error: BaseException | None) -> None:
        where = f"message {layout.name} (id 0x{layout.frame_id:x})"
        if not isinstance(values, Mapping):
            raise EncodeError(
                f"{where}: values must be a mapping of signal name to number, "
                f"got {type(values).__name__}"
            ) from None
        names = layout.signal_names
        extra = [k for k in values if k not in layout._by_name]
        if extra:
            hints = "".join(_did_you_mean(str(k), names) for k in extra[:1])
            raise EncodeError(
                f"{where}: unknown signal(s) {', '.join(map(repr, extra))}{hints}"
            ) from None
        missing = [k for k in names if k not in values]
        if missing:
            raise EncodeError(f"{where}: missing signal(s) {', '.join(missing)}") from None
        for signal in layout.signals:
            value = values[signal.name]
            prefix = f"{where}, signal {signal.name}: value {_describe_value(value)}"
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                try:
                    value = float(value)  # numpy scalars and the like
                except (TypeError, ValueError):
                    raise EncodeError(f"{prefix} is not a number") from None
            if not math.isfinite(value):
                raise EncodeError(f"{prefix} is not finite") from None
            low, high = _range_bounds(signal)
            if (low is not None and not low <= value) or (high is not None and not value <= high):
                raise EncodeError(
                    f"{prefix} is outside [{signal.minimum}, {signal.maximum}]"
                    f"{' ' + signal.unit if signal.unit else ''}"
                ) from None
            raw = _to_raw(signal, value)
            if not signal.raw_minimum <= raw <= signal.raw_maximum:
                kind = "signed" if signal.is_signed else "unsigned"
                raise EncodeError(
                    f"{prefix} gives raw {raw}, outside the {signal.length}-bit {kind} "
                    f"field [{signal.raw_minimum}, {signal.raw_maximum}]"
                ) from None
        raise EncodeError(f"{where}: cannot encode {dict(values)!r}: {error}") from None

    return explain


def _make_fit(layout: MessageLayout) -> Callable[[bytes], bytes]:
    def fit(data: bytes) -> bytes:
        if len(data) < layout.length:
            raise DecodeError(
                f"message {layout.name} (id 0x{layout.frame_id:x}): payload has "
                f"{len(data)} bytes, the message needs {layout.length}"
            )
        return bytes(data[: layout.length])

    return fit


def _compile(layout: MessageLayout, ident: str) -> _Compiled:
    source = _generate_source(layout, ident)
    filename = f"<dbw_bridge.codec {layout.name}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    namespace: dict[str, Any] = {
        "__builtins__": {"round": round, "divmod": divmod, "len": len, "int": int,
                         "Exception": Exception},
        "_Reject": _Reject,
        "_explain": _make_explain(layout),
        "_fit": _make_fit(layout),
    }
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102 - our own generated code
    return _Compiled(layout, namespace[f"decode_{ident}"], namespace[f"encode_{ident}"], source)


# --------------------------------------------------------------------------
# From cantools objects to layouts (load time only)
# --------------------------------------------------------------------------


def _check_layout(layout: MessageLayout) -> None:
    if not 0 <= layout.length <= _MAX_MESSAGE_BYTES:
        raise DbcError(f"message {layout.name}: length {layout.length} is not 0..64 bytes")
    limit = (1 << 29) if layout.is_extended_frame else (1 << 11)
    if not 0 <= layout.frame_id < limit:
        kind = "extended (29-bit)" if layout.is_extended_frame else "standard (11-bit)"
        raise DbcError(f"message {layout.name}: frame id 0x{layout.frame_id:x} is too wide for a {kind} id")
    owner: dict[int, str] = {}
    total = 8 * layout.length
    for signal in layout.signals:
        if not 1 <= signal.length <= _MAX_SIGNAL_BITS:
            raise DbcError(
                f"message {layout.name}, signal {signal.name}: length {signal.length} is not 1..64 bits"
            )
        if signal.scale == 0:
            raise DbcError(f"message {layout.name}, signal {signal.name}: scale is 0")
        shift = _shift(signal, layout.length)
        if shift < 0 or shift + signal.length > total:
            raise DbcError(
                f"message {layout.name}, signal {signal.name}: does not fit in "
                f"{layout.length} bytes (start {signal.start}, length {signal.length}, "
                f"{signal.byte_order})"
            )
        for bit in _bit_positions(signal, layout.length):
            other = owner.setdefault(bit, signal.name)
            if other != signal.name:
                raise DbcError(
                    f"message {layout.name}: signals {other} and {signal.name} overlap (bit {bit})"
                )


def _layout_from_cantools(message: Any) -> MessageLayout:
    """A frozen layout from a cantools ``Message``; DbcError for what we do not support."""
    if message.is_container:
        raise DbcError(f"message {message.name}: container messages are not supported")
    if message.is_multiplexed():
        mux = next((s.name for s in message.signals if s.is_multiplexer), "?")
        raise DbcError(
            f"message {message.name}: multiplexed messages are not supported "
            f"(multiplexer signal {mux})"
        )
    signals = []
    for s in message.signals:
        if s.is_float:
            raise DbcError(
                f"message {message.name}, signal {s.name}: IEEE float signals are not supported"
            )
        choices = s.choices
        signals.append(
            SignalLayout(
                name=s.name,
                start=s.start,
                length=s.length,
                byte_order=s.byte_order,
                is_signed=s.is_signed,
                scale=s.scale,
                offset=s.offset,
                minimum=s.minimum,
                maximum=s.maximum,
                unit=s.unit or "",
                choices=(
                    None
                    if not choices
                    else MappingProxyType({int(k): str(v) for k, v in choices.items()})
                ),
            )
        )
    by_name = {s.name: s for s in signals}
    if len(by_name) != len(signals):
        raise DbcError(f"message {message.name}: two signals share a name")
    cycle = message.cycle_time
    layout = MessageLayout(
        name=message.name,
        frame_id=message.frame_id,
        is_extended_frame=bool(message.is_extended_frame),
        is_fd=bool(message.is_fd),
        length=message.length,
        cycle_time=cycle / 1000.0 if cycle else None,
        senders=tuple(message.senders),
        receivers=tuple(sorted(message.receivers)),
        signals=tuple(signals),
        _by_name=MappingProxyType(by_name),
    )
    _check_layout(layout)
    return layout


def _select(db: Any, messages: Iterable[str | int] | None) -> list[Any]:
    everything = list(db.messages)
    if messages is None:
        return everything
    by_name = {m.name: m for m in everything}
    by_id = {m.frame_id: m for m in everything}
    chosen: list[Any] = []
    for key in messages:
        if isinstance(key, str):
            found = by_name.get(key)
            if found is None:
                raise DbcError(f"no message named {key!r}{_did_you_mean(key, by_name)}")
        elif isinstance(key, int) and not isinstance(key, bool):
            found = by_id.get(key)
            if found is None:
                hint = _did_you_mean(f"0x{key:x}", [f"0x{i:x}" for i in by_id])
                raise DbcError(f"no message with frame id {_frame_id_text(key)}{hint}")
        else:
            raise ValueError(f"messages must hold names or frame ids, got {key!r}")
        if found not in chosen:
            chosen.append(found)
    return chosen


def _identifier(name: str, used: set[str]) -> str:
    base = "".join(c if c.isalnum() or c == "_" else "_" for c in name) or "message"
    ident, n = base, 1
    while ident in used:
        n += 1
        ident = f"{base}_{n}"
    used.add(ident)
    return ident


# --------------------------------------------------------------------------
# The codec
# --------------------------------------------------------------------------


class DbcCodec:
    """Decode and encode the messages of one DBC through precompiled functions."""

    __slots__ = ("_by_id", "_by_name", "_compiled", "_decoders", "_encoders", "source")

    def __init__(self, compiled: Iterable[_Compiled], source: str = "<database>") -> None:
        """Use :meth:`from_file` or :meth:`from_database`."""
        self.source = source
        self._compiled: tuple[_Compiled, ...] = tuple(compiled)
        self._by_id: dict[int, _Compiled] = {}
        self._by_name: dict[str, _Compiled] = {}
        for c in self._compiled:
            other = self._by_id.get(c.layout.frame_id)
            if other is not None:
                raise DbcError(
                    f"{source}: messages {other.layout.name} and {c.layout.name} share frame id "
                    f"{_frame_id_text(c.layout.frame_id)}"
                )
            self._by_id[c.layout.frame_id] = c
            self._by_name[c.layout.name] = c
        self._decoders: dict[int, Decoder] = {i: c.decode for i, c in self._by_id.items()}
        self._encoders: dict[str | int, Encoder] = {}
        for c in self._compiled:
            self._encoders[c.layout.name] = c.encode
            self._encoders[c.layout.frame_id] = c.encode

    # ---- construction --------------------------------------------------

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        messages: Iterable[str | int] | None = None,
        *,
        strict: bool = True,
        encoding: str = "cp1252",
    ) -> DbcCodec:
        """Load a DBC file and compile its messages (all, or those named in ``messages``).

        ``strict`` is passed to cantools (overlapping signals, signals outside
        the frame); the codec itself always refuses overlapping signals, so a
        lenient load needs ``messages=`` to leave such messages out.
        ``encoding`` defaults to cantools' own default.

        :raises DbcError: unreadable file, parse error (with cantools' line and
            column), unknown message in ``messages``, or an unsupported message.
        """
        import cantools  # load time only

        text_path = str(path)
        try:
            text = Path(path).read_text(encoding=encoding)
        except (OSError, UnicodeDecodeError) as error:
            raise DbcError(f"{text_path}: cannot read DBC: {error}") from error
        db = cantools.database.can.Database(strict=strict)
        try:
            db.add_dbc_string(text)
        except Exception as error:  # cantools raises several unrelated types
            raise DbcError(f"{text_path}: {error}") from error
        return cls.from_database(db, messages, source=text_path)

    @classmethod
    def from_database(
        cls,
        db: Any,
        messages: Iterable[str | int] | None = None,
        *,
        source: str = "<database>",
    ) -> DbcCodec:
        """Compile the messages of a loaded ``cantools.database.can.Database``.

        :raises DbcError: unknown message in ``messages`` or an unsupported message.
        """
        try:
            selected = _select(db, messages)
        except DbcError as error:
            raise DbcError(f"{source}: {error}") from None
        used: set[str] = set()
        compiled = []
        for message in selected:
            try:
                layout = _layout_from_cantools(message)
            except DbcError as error:
                hint = "" if messages is not None else "; pass messages= to load the others"
                raise DbcError(f"{source}: {error}{hint}") from None
            compiled.append(_compile(layout, _identifier(layout.name, used)))
        log.debug("compiled %d messages from %s", len(compiled), source)
        return cls(compiled, source)

    # ---- lookup --------------------------------------------------------

    @property
    def messages(self) -> tuple[MessageLayout, ...]:
        """Layouts of every compiled message, in DBC order."""
        return tuple(c.layout for c in self._compiled)

    def __contains__(self, key: object) -> bool:
        return key in self._by_id or key in self._by_name

    def __len__(self) -> int:
        return len(self._compiled)

    def __repr__(self) -> str:
        return f"DbcCodec({self.source!r}, {len(self._compiled)} messages)"

    def _lookup(self, key: str | int) -> _Compiled:
        found = self._by_name.get(key) if isinstance(key, str) else self._by_id.get(key)  # type: ignore[arg-type]
        if found is None:
            if isinstance(key, str):
                raise UnknownNameError(
                    f"{self.source}: no message named {key!r}{_did_you_mean(key, self._by_name)}"
                )
            raise UnknownNameError(f"{self.source}: no message with frame id {_frame_id_text(key)}")
        return found

    def message(self, name_or_frame_id: str | int) -> MessageLayout:
        """The layout of one message; :class:`UnknownNameError` (a KeyError) if absent."""
        return self._lookup(name_or_frame_id).layout

    def decoder(self, name_or_frame_id: str | int) -> Decoder:
        """The compiled ``decode(data)`` of one message, for callers that dispatch themselves."""
        return self._lookup(name_or_frame_id).decode

    def encoder(self, name_or_frame_id: str | int) -> Encoder:
        """The compiled ``encode(values)`` of one message."""
        return self._lookup(name_or_frame_id).encode

    def generated_source(self, name_or_frame_id: str | int) -> str:
        """The Python source compiled for one message (for debugging and review)."""
        return self._lookup(name_or_frame_id).source

    # ---- hot path ------------------------------------------------------

    def decode(self, frame_id: int, data: bytes) -> dict[str, float | int]:
        """Physical values of every signal (enums as raw ints); extra bytes are ignored.

        :raises DecodeError: unknown frame id, or a payload shorter than the message.
        """
        try:
            return self._decoders[frame_id](data)  # generated code raises no KeyError
        except KeyError:
            raise DecodeError(f"{self.source}: unknown frame id {_frame_id_text(frame_id)}") from None

    def encode(self, name_or_frame_id: str | int, values: Mapping[str, float | int]) -> bytes:
        """The full-length payload for physical ``values`` (one per signal, no more).

        :raises EncodeError: unknown message, missing or unknown signal, a value
            that is not a finite number, outside [minimum, maximum] or outside
            the raw range of its bit field. Nothing is ever wrapped or clipped.
        """
        try:
            fn = self._encoders[name_or_frame_id]
        except (KeyError, TypeError):
            if isinstance(name_or_frame_id, str):
                hint = _did_you_mean(name_or_frame_id, self._by_name)
                raise EncodeError(f"{self.source}: no message named {name_or_frame_id!r}{hint}") from None
            raise EncodeError(
                f"{self.source}: no message with frame id {_frame_id_text(name_or_frame_id)}"
            ) from None
        return fn(values)

