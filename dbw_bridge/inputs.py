"""The one receive path: a frame of a received message -> its E2E decision -> the decoded
signals -> the role values in SI units.

One mechanism in two forms that give the same decisions and the same values, bit for bit
(``tests/test_inputs.py`` checks it on the reference DBC, the RAV4 log and frames with E2E faults):

- **streaming**, one frame at a time (the bridge): :meth:`RxMessage.check` (length, then
  E2E), :meth:`RxMessage.decode` (None when a multiplexer value selects no page) and
  :meth:`RxMessage.roles`, or :meth:`RxMessage.receive` for all three;
- **batch**, whole numpy arrays of one message's frames in bus order (``dbw-bridge decode``,
  ``replay --decode-only``, the calibration's extraction): :meth:`RxBatch.receive`, with the
  E2E decisions of :class:`~dbw_bridge.e2e_batch.BatchReceiver`, the values of
  :meth:`~dbw_bridge.codec.DbcCodec.decode_batch`, and no Python loop per frame.

A frame's status is an :class:`~dbw_bridge.e2e.E2EStatus` value, or :data:`NO_PAGE`: it
passed its E2E check, but its multiplexer value selects no page (cantools and the codec
cannot decode it; the bridge counts it as rejected). Only OK and NOT_PROTECTED frames carry
values. A role whose signals are on a multiplexed page is carried by the frames of that page
only, so its freshness is the page's.

Values: numbers as floats in SI units, flags as bool, enums as the bridge's names
(:data:`UNMAPPED` for a raw value the config does not map), and for the DBC-wide decode
(:func:`signal_readings`) the signals as the codec decodes them. IEEE float inputs: a NaN or
infinite number stays NaN or infinite (the supervisor finds it implausible); a flag on a float
signal is NaN, not "set", for a NaN or infinite payload; a role combining several signals is
NaN when any of them is not finite (``min``/``max`` would silently drop a NaN, ``fsum`` raise).

Pure: no clock, no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

import numpy as np

from dbw_bridge.e2e import E2EReceiver, E2EScheme, E2EStatus, make_scheme
from dbw_bridge.errors import DecodeError

if TYPE_CHECKING:
    from dbw_bridge.codec import DbcCodec, MessageLayout
    from dbw_bridge.config import BridgeConfig, InputConfig

__all__ = [
    "NO_PAGE",
    "STATUS_NAMES",
    "UNMAPPED",
    "RoleReading",
    "RxBatch",
    "RxColumns",
    "RxMessage",
    "build_rx_messages",
    "role_reading",
    "signal_readings",
]

#: Value a flag or enum role takes for a raw value the config does not map.
UNMAPPED = "invalid"
#: Status of a frame that passed its E2E check but whose multiplexer value selects no page.
NO_PAGE = len(E2EStatus)
#: Status code -> name (the E2EStatus names, then "NO_PAGE").
STATUS_NAMES: tuple[str, ...] = (*(s.name for s in sorted(E2EStatus)), "NO_PAGE")
_ACCEPTED_MAX = int(E2EStatus.NOT_PROTECTED)  # OK and NOT_PROTECTED carry values
_BAD_DLC = E2EStatus.BAD_DLC
_NOT_PROTECTED = E2EStatus.NOT_PROTECTED
_PAGE_CACHE = 256  # page plans kept per multiplexed message (keys are the multiplexer values)

Decoded = Mapping[str, Any]
Columns = Mapping[str, np.ndarray]
T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class RoleReading:
    """How one role (or, for the DBC-wide decode, one signal) is computed from a decoded frame.

    ``convert`` takes the decoded dict of one frame, ``convert_batch`` the decoded arrays of
    the frames that carry the role (plain arrays, one row a frame); both give the same values.
    ``kind`` is "number", "flag", "enum" or "signal" (how a table writes the value).
    """

    role: str
    signals: tuple[str, ...]
    kind: str
    convert: Callable[[Decoded], Any]
    convert_batch: Callable[[Columns], np.ndarray]


# ---------------------------------------------------------------- converters


def _finite(values: Sequence[Any]) -> bool:
    return all(map(math.isfinite, values))


def _fsum(values: Sequence[Any]) -> float:
    """``math.fsum``, NaN when the exact sum overflows (it raises there)."""
    try:
        return math.fsum(values)
    except OverflowError:
        return math.nan


def _row_wise(convert: Callable[[Decoded], Any], signals: tuple[str, ...], columns: Columns,
              dtype: Any = np.float64) -> np.ndarray:
    """The scalar converter applied row by row: the exact fallback for exotic columns (Python ints)."""
    lists = [columns[s].tolist() for s in signals]
    return np.array([convert(dict(zip(signals, row))) for row in zip(*lists)], dtype=dtype)


def _number(cfg: InputConfig) -> tuple[Callable[[Decoded], Any], Callable[[Columns], np.ndarray]]:
    """A quantity in SI units: one signal times the unit factor, or several combined."""
    signals = cfg.signals
    factor = cfg.factor
    if len(signals) == 1:
        name = signals[0]
        if factor == 1.0:
            return (lambda decoded: float(decoded[name]),
                    lambda columns: np.asarray(columns[name], dtype=np.float64))

        def scaled(columns: Columns) -> np.ndarray:
            column = columns[name]
            if column.dtype == object:  # Python ints times a float, as the scalar path
                return np.array([v * factor for v in column.tolist()], dtype=np.float64)
            return column.astype(np.float64) * factor  # int -> double, then the same product

        return (lambda decoded: decoded[name] * factor), scaled
    count = len(signals)
    if cfg.combine == "mean":
        def mean(decoded: Decoded) -> float:
            values = [decoded[s] for s in signals]
            return _fsum(values) / count * factor if _finite(values) else math.nan

        def mean_batch(columns: Columns) -> np.ndarray:
            cols = [columns[s] for s in signals]
            if any(c.dtype == object for c in cols):
                return _row_wise(mean, signals, columns)
            finite = np.logical_and.reduce([np.isfinite(c) for c in cols])
            sums = np.fromiter(map(_fsum, zip(*(c.tolist() for c in cols))), dtype=np.float64, count=len(cols[0]))
            with np.errstate(invalid="ignore", over="ignore"):
                return np.where(finite, sums / count * factor, np.nan)

        return mean, mean_batch
    pick = min if cfg.combine == "min" else max

    def extreme(decoded: Decoded) -> float:
        values = [decoded[s] for s in signals]
        return pick(values) * factor if _finite(values) else math.nan

    def extreme_batch(columns: Columns) -> np.ndarray:
        cols = [columns[s] for s in signals]
        if len({c.dtype for c in cols}) > 1 or cols[0].dtype == object:  # exact mixed comparisons
            return _row_wise(extreme, signals, columns)
        best = cols[0]
        for column in cols[1:]:  # Python's min/max: a later value replaces only when strictly better
            best = np.where(column < best if pick is min else column > best, column, best)
        finite = np.logical_and.reduce([np.isfinite(c) for c in cols])
        with np.errstate(invalid="ignore", over="ignore"):
            return np.where(finite, best.astype(np.float64) * factor, np.nan)

    return extreme, extreme_batch


def _flag(name: str, is_float: bool) -> tuple[Callable[[Decoded], Any], Callable[[Columns], np.ndarray]]:
    """Set when the signal is not 0; on an IEEE float signal NaN for a NaN or infinite payload."""
    if not is_float:
        return (lambda decoded: decoded[name] != 0), (lambda columns: columns[name] != 0)

    def flag(decoded: Decoded) -> Any:
        value = decoded[name]
        return value != 0 if math.isfinite(value) else math.nan

    def flag_batch(columns: Columns) -> np.ndarray:
        column = columns[name]
        return np.where(np.isfinite(column), (column != 0).astype(np.float64), np.nan)

    return flag, flag_batch


def _enum(name: str, table: Mapping[int, str]) -> tuple[Callable[[Decoded], Any], Callable[[Columns], np.ndarray]]:
    """The bridge's name of the raw value (:data:`UNMAPPED` for one the config does not map)."""
    table = dict(table)

    def enum(decoded: Decoded) -> str:
        return table.get(int(decoded[name]), UNMAPPED)

    def enum_batch(columns: Columns) -> np.ndarray:
        column = columns[name]
        if not len(column):
            return np.empty(0, dtype=object)
        keys, index = np.unique(column, return_inverse=True)  # the scalar rule once per distinct value
        names = np.array([table.get(int(k), UNMAPPED) for k in keys.tolist()], dtype=object)
        return names[index.reshape(-1)]

    return enum, enum_batch


def role_reading(cfg: InputConfig) -> RoleReading:
    """How ``cfg``'s role is read from a decoded frame (streaming and batch)."""
    if cfg.values is not None:
        return RoleReading(cfg.role, cfg.signals, "enum", *_enum(cfg.signals[0], cfg.values))
    if cfg.si_unit == "":
        return RoleReading(cfg.role, cfg.signals, "flag", *_flag(cfg.signals[0], cfg.is_float))
    return RoleReading(cfg.role, cfg.signals, "number", *_number(cfg))


def signal_readings(layout: MessageLayout, names: Sequence[str] | None = None) -> tuple[RoleReading, ...]:
    """One reading per signal (all, or ``names``) as the codec decodes it: the DBC-wide decode."""
    readings = []
    for name in names if names is not None else layout.signal_names:
        layout.signal(name)  # unknown or ignored signal: the codec's error naming it
        readings.append(RoleReading(name, (name,), "signal", _item(name), _item(name)))
    return tuple(readings)


def _item(name: str) -> Callable[[Mapping[str, Any]], Any]:
    return lambda values: values[name]


# ---------------------------------------------------------------- one message


class RxMessage:
    """One received message: its length rule, E2E receiver, decoder and the readings it carries.

    ``exact_length``: a frame of another length than the DBC's is BAD_DLC (the bridge's rule);
    False: only a shorter one is (cantools' ``decode`` rule: extra bytes are ignored).
    """

    __slots__ = ("_decode", "_multiplexers", "can_id", "codec", "exact_length", "frame_id", "layout",
                 "length", "max_counter_delta", "name", "readings", "receiver", "scheme")

    def __init__(self, codec: DbcCodec, name: str, scheme: E2EScheme, readings: Sequence[RoleReading],
                 max_counter_delta: int = 1, exact_length: bool = True) -> None:
        layout = codec.message(name)
        self.codec = codec
        self.layout = layout
        self.name = layout.name
        self.frame_id = layout.frame_id
        self.can_id = layout.frame_id | (0x80000000 if layout.is_extended_frame else 0)
        self.length = layout.length
        self.exact_length = exact_length
        self.scheme = scheme
        self.max_counter_delta = max_counter_delta
        self.receiver = E2EReceiver(scheme, layout.frame_id, max_counter_delta=max_counter_delta)
        self.readings = tuple(readings)
        self._decode = codec.decoder(layout.frame_id)
        self._multiplexers = layout.multiplexers if layout.is_multiplexed else ()

    @property
    def is_multiplexed(self) -> bool:
        """Whether frames carry pages (then a reading is carried only by its page's frames)."""
        return bool(self._multiplexers)

    def check(self, data: bytes | bytearray) -> E2EStatus:
        """The frame's E2E decision: BAD_DLC for a frame of the wrong length, else the receiver's."""
        size = len(data)
        if size != self.length and (self.exact_length or size < self.length):
            return _BAD_DLC
        return self.receiver.check(data)

    def decode(self, data: bytes | bytearray) -> dict[str, Any] | None:
        """The frame's signals (a checked frame); None when a multiplexer value selects no page."""
        if not self._multiplexers:
            return self._decode(data)
        try:
            return self._decode(data)
        except DecodeError:  # the only one left after the length check: a value without a page
            return None

    def carried(self, decoded: Decoded) -> tuple[RoleReading, ...]:
        """The readings a decoded frame carries: all of them, or on a multiplexed message those whose
        signals are all on the frame's page(s)."""
        if not self._multiplexers:
            return self.readings
        return tuple(r for r in self.readings if all(s in decoded for s in r.signals))

    def roles(self, decoded: Decoded) -> dict[str, Any]:
        """``{role: value}`` of the readings ``decoded`` carries."""
        return {r.role: r.convert(decoded) for r in self.carried(decoded)}

    def receive(self, data: bytes | bytearray) -> tuple[int, dict[str, Any] | None]:
        """Check, decode and read one frame: ``(status, {role: value})``, values None unless accepted."""
        status = self.check(data)
        if status > _NOT_PROTECTED:
            return status, None
        decoded = self.decode(data)
        if decoded is None:
            return NO_PAGE, None
        return status, self.roles(decoded)

    def paged(self, prepare: Callable[[tuple[RoleReading, ...]], T]) -> Callable[[bytes], tuple[T | None, Any]]:
        """For the bridge's hot path on a multiplexed message: ``data -> (prepare(readings carried),
        decoded)``, or ``(None, None)`` when the multiplexer value selects no page. ``prepare`` runs
        once per page (the plans are kept by the multiplexer values)."""
        decode, carried, muxes = self.decode, self.carried, self._multiplexers
        plans: dict[tuple[Any, ...], T] = {}

        def paged(data: bytes) -> tuple[T | None, Any]:
            decoded = decode(data)
            if decoded is None:
                return None, None
            key = tuple([decoded.get(m) for m in muxes])
            plan = plans.get(key)
            if plan is None:
                if len(plans) >= _PAGE_CACHE:  # float multiplexers: many values, few pages
                    plans.clear()
                plan = plans[key] = prepare(carried(decoded))
            return plan, decoded

        return paged

    def batch(self) -> RxBatch:
        """A batch receiver of this message, with its own E2E state (starts like a fresh receiver)."""
        return RxBatch(self)


@dataclass(slots=True)
class RxColumns:
    """What :meth:`RxBatch.receive` found for a batch of one message's frames.

    ``status``: per row, an E2EStatus value or :data:`NO_PAGE` (uint8). ``data``: per reading,
    one array over the rows, and ``present``: per reading, True on the rows that carry it (accepted,
    and on a page with the reading); elsewhere ``data`` holds no value (zeros, or None for names).
    :attr:`values` is the same as masked arrays (plain arrays are what ``replay --decode-only`` reads:
    numpy.ma's import and per-array overhead were about 3 % of it, ``tools/bench_replay``).
    """

    status: np.ndarray
    data: dict[str, np.ndarray]
    present: dict[str, np.ndarray]

    @property
    def values(self) -> dict[str, np.ma.MaskedArray]:
        """Per reading, one masked array over the rows, masked where the row is not accepted or does
        not carry the reading (another page)."""
        return {role: np.ma.MaskedArray(column, mask=~self.present[role]) for role, column in self.data.items()}

    @property
    def accepted(self) -> np.ndarray:
        """Rows that carry values (OK and NOT_PROTECTED)."""
        return self.status <= _ACCEPTED_MAX


class RxBatch:
    """:class:`RxMessage`'s decisions and values for whole arrays of frames; the E2E counter
    carries from one batch to the next, as the streaming receiver's does."""

    def __init__(self, rx: RxMessage) -> None:
        from dbw_bridge.e2e_batch import BatchReceiver

        self.rx = rx
        self.receiver = BatchReceiver(rx.scheme, rx.frame_id, max_counter_delta=rx.max_counter_delta)
        self.decoder = rx.codec.batch_decoder(rx.frame_id)

    def receive(self, payloads: np.ndarray, lengths: np.ndarray) -> RxColumns:
        """The statuses and reading values of ``payloads`` (2-D uint8, one row a frame in bus order,
        at least as wide as the longest frame) whose real lengths are ``lengths``."""
        rx = self.rx
        rows = len(payloads)
        lengths = np.asarray(lengths)
        wrong = lengths != rx.length if rx.exact_length else lengths < rx.length
        # the receiver takes no row of another length than the scheme's (BAD_DLC, its counter untouched)
        status = self.receiver.check(payloads, lengths=lengths)
        status[wrong] = int(_BAD_DLC)
        taken = np.flatnonzero(status <= _ACCEPTED_MAX)
        data: dict[str, np.ndarray] = {}
        present: dict[str, np.ndarray] = {}
        signals: dict[str, np.ndarray] = {}
        pages: dict[str, np.ndarray] = {}  # paged signal -> the rows of ``taken`` that carry it
        if len(taken):
            signals, pages, no_page = self.decoder.plain_pages(payloads[taken])
            if no_page.any():
                status[taken[no_page]] = NO_PAGE
                keep = ~no_page
                taken = taken[keep]
                signals = {name: column[keep] for name, column in signals.items()}
                pages = {name: rows[keep] for name, rows in pages.items()}
        for reading in rx.readings:
            where, plain = taken, {}
            if len(taken):
                carried = None
                for s in reading.signals:
                    if s in pages:
                        carried = pages[s] if carried is None else carried & pages[s]
                where = taken if carried is None else taken[carried]
                plain = {s: signals[s] if carried is None else signals[s][carried] for s in reading.signals}
            converted = reading.convert_batch(plain) if len(where) else np.empty(0)
            out = np.zeros(rows, dtype=converted.dtype) if converted.dtype != object else np.empty(rows, dtype=object)
            here = np.zeros(rows, dtype=bool)
            if len(where):
                out[where] = converted
                here[where] = True
            data[reading.role], present[reading.role] = out, here
        return RxColumns(status, data, present)


# ---------------------------------------------------------------- a config's messages


def build_rx_messages(config: BridgeConfig) -> dict[int, RxMessage]:
    """The received messages of ``config`` by frame id (inputs and monitored messages)."""
    tx_ids = {o.frame_id for o in config.outputs.values()}
    result: dict[int, RxMessage] = {}
    for message in config.messages.values():
        if message.frame_id in tx_ids:
            continue
        readings = tuple(role_reading(cfg) for cfg in config.inputs.values() if cfg.message == message.name)
        result[message.frame_id] = config_rx(config, message.name, readings)
    return result


def config_rx(config: BridgeConfig, name: str, readings: Sequence[RoleReading]) -> RxMessage:
    """``readings`` of the configured message ``name``, with its E2E scheme and counter rule."""
    message = config.messages[name]
    scheme = make_scheme(message.e2e, message.length, **message.e2e_options)
    return RxMessage(config.codec, name, scheme, readings, max_counter_delta=message.max_counter_delta)
