"""End-to-end protection: rolling counters and checksums (hot path).

A *scheme* is a handful of pure functions over bytes, built once per message
by :func:`make_scheme` from the :data:`SCHEMES` table and chosen per message
in the configuration (never guessed from a file or message name):

``crc8_j1850``
    CRC-8/SAE-J1850 (poly 0x1D, init 0xFF, final XOR 0xFF) over the frame ID
    as two bytes little-endian, then every payload byte except the checksum
    byte; 4-bit rolling counter in the low nibble of ``counter_byte``.
    Defaults: checksum in the last byte, counter in the byte before it (the
    reference vehicle's contract, ``docs/e2e.md``).
``toyota``
    Toyota's sum checksum: (sum of the ID's bytes + DLC + every payload byte
    but the last) mod 256, in the last byte. No counter.
``autosar_p01``, ``autosar_p02``, ``autosar_p05``
    AUTOSAR E2E profiles 1 (CRC-8/SAE-J1850 with a 16-bit Data ID, four Data
    ID modes, 4-bit counter 0..14), 2 (CRC-8H2F with a Data ID per counter
    value, 4-bit counter) and 5 (CRC-16/CCITT with a 16-bit Data ID, 8-bit
    counter); offsets and lengths in bits as in an AUTOSAR configuration. The
    counter rules are :class:`E2EReceiver`'s, not the AUTOSAR state machine's.
``none``
    No protection: every frame is :attr:`E2EStatus.NOT_PROTECTED` (accepted).

:class:`E2EReceiver` adds counter tracking on top of a scheme's check, and
:class:`E2ESender` fills counter and checksum for transmission. Every check
returns an explicit :class:`E2EStatus`, never ``None`` or a bare bool.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from enum import IntEnum
from types import MappingProxyType
from typing import Any

from dbw_bridge.crc import (
    H2F_TABLE,
    J1850_TABLE,
    crc8_h2f_update,
    crc8_j1850,
    crc8_j1850_table,
    crc8_j1850_update,
    crc16_ccitt_update,
)

__all__ = [
    "E2EReceiver",
    "E2EScheme",
    "E2ESender",
    "E2EStatus",
    "SCHEMES",
    "SchemeFactory",
    "crc8_j1850",
    "crc8_j1850_table",
    "make_scheme",
]


class E2EStatus(IntEnum):
    """Outcome of an end-to-end check; only OK and NOT_PROTECTED are accepted."""

    OK = 0
    NOT_PROTECTED = 1
    BAD_DLC = 2
    BAD_CHECKSUM = 3
    STALE_COUNTER = 4
    COUNTER_JUMP = 5

    @property
    def accepted(self) -> bool:
        """True when the frame may be used (OK or NOT_PROTECTED)."""
        return self.value <= 1


# Module-level aliases: an enum member looked up on its class costs several times a global (tools/bench_tricks,
# "enum member"); a receiver's check makes two or three lookups a frame.
_OK = E2EStatus.OK
_NOT_PROTECTED = E2EStatus.NOT_PROTECTED
_BAD_DLC = E2EStatus.BAD_DLC
_BAD_CHECKSUM = E2EStatus.BAD_CHECKSUM
_STALE_COUNTER = E2EStatus.STALE_COUNTER
_COUNTER_JUMP = E2EStatus.COUNTER_JUMP

Bytes = bytes | bytearray | memoryview


@dataclass(frozen=True, slots=True)
class E2EScheme:
    """One message's protection: pure functions bound to its DLC and byte positions.

    :ivar name: the scheme's name in :data:`SCHEMES`.
    :ivar dlc: the payload length every protected frame must have (None: any).
    :ivar counter_modulus: how the counter wraps (16 for 0..15, 15 for AUTOSAR profile 1's
        0..14, 256 for profile 5), None when there is no counter.
    :ivar compute: ``compute(frame_id, data) -> int``, the checksum ``data`` should carry.
    :ivar apply: ``apply(frame_id, buf, counter) -> None``, write counter and checksum
        into ``buf`` (a bytearray of length ``dlc``) in place.
    :ivar check: ``check(frame_id, data) -> E2EStatus``, DLC and checksum only.
    :ivar counter: ``counter(data) -> int | None``, the rolling counter, None without one.
    """

    name: str
    dlc: int | None
    counter_modulus: int | None
    compute: Callable[[int, Bytes], int]
    apply: Callable[[int, bytearray, int | None], None]
    check: Callable[[int, Bytes], E2EStatus]
    counter: Callable[[Bytes], int | None]
    options: Mapping[str, Any]
    #: Optional fast paths bound to one frame ID (the ID's CRC bytes folded in once):
    #: ``sealer(frame_id)`` -> ``seal(payload, counter) -> bytes``, the payload with counter and
    #: checksum written as :attr:`apply` would; ``checker(frame_id)`` -> ``check(data) -> E2EStatus``
    #: as :attr:`check`. None: :class:`E2ESender` and :class:`E2EReceiver` use ``apply``/``check``.
    sealer: Callable[[int], Callable[[Bytes, int | None], bytes]] | None = None
    checker: Callable[[int], Callable[[Bytes], E2EStatus]] | None = None
    #: The payload bits :attr:`apply` writes (counter, checksum, profile 1's Data ID nibble) as a mask over
    #: the frame read as a little-endian integer (bit ``8*i + j`` is bit ``j`` of byte ``i``): a mapped signal
    #: must not use them (checked by the config loader).
    writes: int = 0


@dataclass(frozen=True, slots=True)
class SchemeFactory:
    """An entry of :data:`SCHEMES`: how to build a scheme and which options it takes."""

    name: str
    build: Callable[..., E2EScheme]
    options: tuple[str, ...]
    summary: str
    #: options without a default: (name, what to give)
    required: tuple[tuple[str, str], ...] = ()


_CRC8_TABLE = J1850_TABLE


def _check_dlc(dlc: int, minimum: int) -> None:
    if not isinstance(dlc, int) or isinstance(dlc, bool) or not minimum <= dlc <= 64:
        raise ValueError(f"dlc must be an int in {minimum}..64, got {dlc!r}")


def _check_position(option: str, value: object, dlc: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value < dlc:
        raise ValueError(f"{option} must be a byte index in 0..{dlc - 1} for DLC {dlc}, got {value!r}")
    return value


def _build_crc8_j1850(dlc: int, *, checksum_byte: int | None = None,
                      counter_byte: int | None = None) -> E2EScheme:
    """CRC-8/SAE-J1850 over the ID (2 bytes, little-endian) and the payload but its checksum."""
    _check_dlc(dlc, 2)
    cks = _check_position("checksum_byte", dlc - 1 if checksum_byte is None else checksum_byte, dlc)
    ctr = _check_position("counter_byte", dlc - 2 if counter_byte is None else counter_byte, dlc)
    if cks == ctr:
        raise ValueError(f"checksum_byte and counter_byte must differ, both are {cks}")
    table = _CRC8_TABLE
    # The covered byte positions in order (one loop for every layout: a second loop over the default
    # layout's prefix slice measured 1.01x, so it went).
    covered = tuple(i for i in range(dlc) if i != cks)

    def compute(frame_id: int, data: Bytes) -> int:
        crc = table[0xFF ^ (frame_id & 0xFF)]
        crc = table[crc ^ ((frame_id >> 8) & 0xFF)]
        for i in covered:
            crc = table[crc ^ data[i]]
        return crc ^ 0xFF

    def apply(frame_id: int, buf: bytearray, counter: int | None) -> None:
        if len(buf) != dlc:
            raise ValueError(f"crc8_j1850: buffer has {len(buf)} bytes, expected DLC {dlc}")
        if counter is None or not 0 <= counter <= 15:
            raise ValueError(f"crc8_j1850: counter must be in 0..15, got {counter!r}")
        buf[ctr] = (buf[ctr] & 0xF0) | counter
        buf[cks] = compute(frame_id, buf)

    def check(frame_id: int, data: Bytes) -> E2EStatus:
        if len(data) != dlc:
            return _BAD_DLC
        if compute(frame_id, data) != data[cks]:
            return _BAD_CHECKSUM
        return _OK

    def counter(data: Bytes) -> int | None:
        return data[ctr] & 0x0F

    def id_start(frame_id: int) -> int:
        """The CRC register after the two ID bytes (the same for every frame of the ID)."""
        return table[table[0xFF ^ (frame_id & 0xFF)] ^ ((frame_id >> 8) & 0xFF)]

    def sealer(frame_id: int) -> Callable[[Bytes, int | None], bytes]:
        start = id_start(frame_id)

        def seal(payload: Bytes, counter: int | None) -> bytes:
            # apply() with compute() inlined and the ID bytes folded into ``start``: 1.2x
            # (tools/bench_tricks, "sealer(id)(payload) vs apply(id, buf)")
            if len(payload) != dlc:
                raise ValueError(f"crc8_j1850: buffer has {len(payload)} bytes, expected DLC {dlc}")
            if counter is None or not 0 <= counter <= 15:
                raise ValueError(f"crc8_j1850: counter must be in 0..15, got {counter!r}")
            buf = bytearray(payload)
            buf[ctr] = (buf[ctr] & 0xF0) | counter
            crc = start
            for i in covered:
                crc = table[crc ^ buf[i]]
            buf[cks] = crc ^ 0xFF
            return bytes(buf)

        return seal

    def checker(frame_id: int) -> Callable[[Bytes], E2EStatus]:
        start = id_start(frame_id)

        def check_id(data: Bytes) -> E2EStatus:
            # check() with compute() inlined and the ID bytes folded into ``start``: 1.2x
            # (tools/bench_tricks, "checker(id)(data) vs check(id, data)")
            if len(data) != dlc:
                return _BAD_DLC
            crc = start
            for i in covered:
                crc = table[crc ^ data[i]]
            return _OK if crc ^ 0xFF == data[cks] else _BAD_CHECKSUM

        return check_id

    return E2EScheme("crc8_j1850", dlc, 16, compute, apply, check, counter,
                     MappingProxyType({"checksum_byte": cks, "counter_byte": ctr}), sealer, checker,
                     writes=0xFF << 8 * cks | 0x0F << 8 * ctr)


def _build_toyota(dlc: int) -> E2EScheme:
    """Toyota's sum checksum (ID bytes + DLC + payload but the last byte) in the last byte."""
    _check_dlc(dlc, 1)
    last = dlc - 1

    def compute(frame_id: int, data: Bytes) -> int:
        id_sum = (frame_id & 0xFF) + ((frame_id >> 8) & 0xFF) + ((frame_id >> 16) & 0xFF) + (frame_id >> 24)
        return (id_sum + len(data) + sum(data[:last])) & 0xFF

    def apply(frame_id: int, buf: bytearray, counter: int | None = None) -> None:
        if len(buf) != dlc:
            raise ValueError(f"toyota: buffer has {len(buf)} bytes, expected DLC {dlc}")
        buf[last] = compute(frame_id, buf)

    def check(frame_id: int, data: Bytes) -> E2EStatus:
        if len(data) != dlc:
            return _BAD_DLC
        if compute(frame_id, data) != data[last]:
            return _BAD_CHECKSUM
        return _OK

    def counter(data: Bytes) -> int | None:
        return None

    return E2EScheme("toyota", dlc, None, compute, apply, check, counter, MappingProxyType({}),
                     writes=0xFF << 8 * last)


# --- AUTOSAR E2E profiles 1, 2 and 5 ---------------------------------------------


def _int_option(scheme: str, name: str, value: object, low: int, high: int, what: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{scheme}: {name} must be an integer in {low}..{high}{what}, got {value!r}")
    return value


def _bit_offset(scheme: str, name: str, value: object, step: int, width: int, data_length: int) -> int:
    """A bit offset: a multiple of ``step`` with ``width`` bits inside the protected data."""
    offset = _int_option(scheme, name, value, 0, data_length - width, f" (bits, within data_length {data_length})")
    if offset % step:
        raise ValueError(f"{scheme}: {name} must be a multiple of {step} bits, got {offset}")
    return offset


def _data_length(scheme: str, value: object, dlc: int, minimum: int) -> int:
    """The protected length in bits (AUTOSAR's DataLength): whole bytes, at most the frame."""
    if value is None:
        return 8 * dlc
    length = _int_option(scheme, "data_length", value, minimum, 8 * dlc, f" (bits, for DLC {dlc})")
    if length % 8:
        raise ValueError(f"{scheme}: data_length must be whole bytes (a multiple of 8 bits), got {length}")
    return length


def _nibble(data: Bytes, offset: int) -> int:
    """The 4 bits at bit ``offset`` (a multiple of 4): low nibble of the byte, or the high one."""
    byte = data[offset // 8]
    return byte >> 4 if offset % 8 else byte & 0x0F


def _set_nibble(buf: bytearray, offset: int, value: int) -> None:
    i = offset // 8
    buf[i] = (buf[i] & 0x0F) | (value << 4) if offset % 8 else (buf[i] & 0xF0) | value


def _checks(name: str, dlc: int, compute: Callable[[int, Bytes], int], crc_at: Callable[[Bytes], int],
            header_ok: Callable[[Bytes], bool] | None = None) -> Callable[[int, Bytes], E2EStatus]:
    def check(frame_id: int, data: Bytes) -> E2EStatus:
        if len(data) != dlc:
            return _BAD_DLC
        if header_ok is not None and not header_ok(data):
            return _BAD_CHECKSUM  # an E2E header no sender of the profile writes
        return _OK if compute(frame_id, data) == crc_at(data) else _BAD_CHECKSUM

    return check


_P01_MODES = ("both", "alt", "low", "nibble")


def _build_autosar_p01(dlc: int, *, data_id: int | None = None, data_id_mode: str = "both",
                       crc_offset: int = 0, counter_offset: int = 8, data_id_nibble_offset: int | None = None,
                       data_length: int | None = None) -> E2EScheme:
    """AUTOSAR E2E profile 1: CRC-8/SAE-J1850 over the Data ID and the data, 4-bit counter 0..14.

    The CRC runs from register 0x00 without final XOR (AUTOSAR's start value
    0xFF and the profile's final XOR cancel) over the Data ID bytes the mode
    selects (``both``: low then high; ``low``; ``alt``: low for an even
    counter, high for an odd one; ``nibble``: low then 0x00, the high byte's
    low nibble travelling in the data at ``data_id_nibble_offset``), then over
    the protected bytes but the CRC byte.
    """
    name = "autosar_p01"
    _check_dlc(dlc, 2)
    length = _data_length(name, data_length, dlc, 16)
    if data_id_mode not in _P01_MODES:
        raise ValueError(f"{name}: data_id_mode must be one of {', '.join(_P01_MODES)}, got {data_id_mode!r}")
    nibble_mode = data_id_mode == "nibble"
    data_id = _int_option(name, "data_id", data_id, 0, 0x0FFF if nibble_mode else 0xFFFF,
                          " (12 bits in nibble mode)" if nibble_mode else "")
    crc_at = _bit_offset(name, "crc_offset", crc_offset, 8, 8, length)
    ctr_at = _bit_offset(name, "counter_offset", counter_offset, 4, 4, length)
    if ctr_at // 8 == crc_at // 8:
        raise ValueError(f"{name}: the counter (counter_offset {ctr_at}) is inside the CRC byte "
                         f"(crc_offset {crc_at})")
    nib_at = None
    if nibble_mode:
        nib_at = _bit_offset(name, "data_id_nibble_offset", 12 if data_id_nibble_offset is None
                             else data_id_nibble_offset, 4, 4, length)
        if nib_at // 8 == crc_at // 8 or nib_at == ctr_at:
            raise ValueError(f"{name}: data_id_nibble_offset {nib_at} overlaps the CRC byte or the counter")
    elif data_id_nibble_offset is not None:
        raise ValueError(f"{name}: data_id_nibble_offset is only used with data_id_mode nibble")
    table = J1850_TABLE
    low, high = data_id & 0xFF, data_id >> 8
    start = {"both": crc8_j1850_update(0, (low, high)), "low": crc8_j1850_update(0, (low,)),
             "nibble": crc8_j1850_update(0, (low, 0))}
    start_even, start_odd = crc8_j1850_update(0, (low,)), crc8_j1850_update(0, (high,))
    crc_byte = crc_at // 8
    covered = tuple(i for i in range(length // 8) if i != crc_byte)
    id_nibble = high & 0x0F

    def compute(frame_id: int, data: Bytes) -> int:
        if data_id_mode == "alt":
            crc = start_odd if _nibble(data, ctr_at) & 1 else start_even
        else:
            crc = start[data_id_mode]
        for i in covered:
            crc = table[crc ^ data[i]]
        return crc

    def header_ok(data: Bytes) -> bool:
        if _nibble(data, ctr_at) > 14:
            return False
        return nib_at is None or _nibble(data, nib_at) == id_nibble

    def apply(frame_id: int, buf: bytearray, counter: int | None) -> None:
        if len(buf) != dlc:
            raise ValueError(f"{name}: buffer has {len(buf)} bytes, expected DLC {dlc}")
        if counter is None or not 0 <= counter <= 14:
            raise ValueError(f"{name}: counter must be in 0..14, got {counter!r}")
        _set_nibble(buf, ctr_at, counter)
        if nib_at is not None:
            _set_nibble(buf, nib_at, id_nibble)
        buf[crc_byte] = compute(frame_id, buf)

    def counter(data: Bytes) -> int | None:
        return _nibble(data, ctr_at)

    options = {"data_id": data_id, "data_id_mode": data_id_mode, "crc_offset": crc_at,
               "counter_offset": ctr_at, "data_length": length}
    if nib_at is not None:
        options["data_id_nibble_offset"] = nib_at
    check = _checks(name, dlc, compute, lambda data: data[crc_byte], header_ok)
    writes = 0xFF << crc_at | 0x0F << ctr_at | (0x0F << nib_at if nib_at is not None else 0)
    return E2EScheme(name, dlc, 15, compute, apply, check, counter, MappingProxyType(options), writes=writes)


def _build_autosar_p02(dlc: int, *, data_id_list: Sequence[int] | None = None,
                       data_length: int | None = None) -> E2EScheme:
    """AUTOSAR E2E profile 2: CRC-8H2F in byte 0 over bytes 1.. and the counter's Data ID.

    The 4-bit counter is the low nibble of byte 1; ``data_id_list[counter]``
    enters the CRC after the data (AUTOSAR's DataIDList, 16 values).
    """
    name = "autosar_p02"
    _check_dlc(dlc, 2)
    length = _data_length(name, data_length, dlc, 16)
    if isinstance(data_id_list, (str, bytes)) or not isinstance(data_id_list, Sequence) or len(data_id_list) != 16:
        raise ValueError(f"{name}: data_id_list must be a list of 16 Data IDs (0..255), one per counter "
                         f"value, got {data_id_list!r}")
    ids = tuple(_int_option(name, f"data_id_list[{i}]", v, 0, 255) for i, v in enumerate(data_id_list))
    table = H2F_TABLE
    n = length // 8

    def compute(frame_id: int, data: Bytes) -> int:
        crc = crc8_h2f_update(0xFF, data[1:n])
        return table[crc ^ ids[data[1] & 0x0F]] ^ 0xFF

    def apply(frame_id: int, buf: bytearray, counter: int | None) -> None:
        if len(buf) != dlc:
            raise ValueError(f"{name}: buffer has {len(buf)} bytes, expected DLC {dlc}")
        if counter is None or not 0 <= counter <= 15:
            raise ValueError(f"{name}: counter must be in 0..15, got {counter!r}")
        buf[1] = (buf[1] & 0xF0) | counter
        buf[0] = compute(frame_id, buf)

    def counter(data: Bytes) -> int | None:
        return data[1] & 0x0F

    check = _checks(name, dlc, compute, lambda data: data[0])
    return E2EScheme(name, dlc, 16, compute, apply, check, counter,
                     MappingProxyType({"data_id_list": ids, "data_length": length}), writes=0x0FFF)


def _build_autosar_p05(dlc: int, *, data_id: int | None = None, offset: int = 0,
                       data_length: int | None = None) -> E2EScheme:
    """AUTOSAR E2E profile 5: CRC-16/CCITT (little-endian at ``offset``), then an 8-bit counter.

    The CRC runs over the protected bytes but its own two, then the Data ID
    low byte and high byte.
    """
    name = "autosar_p05"
    _check_dlc(dlc, 3)
    length = _data_length(name, data_length, dlc, 24)
    data_id = _int_option(name, "data_id", data_id, 0, 0xFFFF)
    at = _bit_offset(name, "offset", offset, 8, 24, length) // 8
    n = length // 8
    tail = (data_id & 0xFF, data_id >> 8)

    def compute(frame_id: int, data: Bytes) -> int:
        crc = crc16_ccitt_update(0xFFFF, data[:at])
        crc = crc16_ccitt_update(crc, data[at + 2:n])
        return crc16_ccitt_update(crc, tail)

    def apply(frame_id: int, buf: bytearray, counter: int | None) -> None:
        if len(buf) != dlc:
            raise ValueError(f"{name}: buffer has {len(buf)} bytes, expected DLC {dlc}")
        if counter is None or not 0 <= counter <= 255:
            raise ValueError(f"{name}: counter must be in 0..255, got {counter!r}")
        buf[at + 2] = counter
        crc = compute(frame_id, buf)
        buf[at], buf[at + 1] = crc & 0xFF, crc >> 8

    def counter(data: Bytes) -> int | None:
        return data[at + 2]

    check = _checks(name, dlc, compute, lambda data: data[at] | data[at + 1] << 8)
    return E2EScheme(name, dlc, 256, compute, apply, check, counter,
                     MappingProxyType({"data_id": data_id, "offset": 8 * at, "data_length": length}),
                     writes=0xFFFFFF << 8 * at)


def _build_none(dlc: int | None = None) -> E2EScheme:
    """No protection: nothing is written, every frame is NOT_PROTECTED."""

    def compute(frame_id: int, data: Bytes) -> int:
        return 0

    def apply(frame_id: int, buf: bytearray, counter: int | None = None) -> None:
        return None

    def check(frame_id: int, data: Bytes) -> E2EStatus:
        return _NOT_PROTECTED

    def counter(data: Bytes) -> int | None:
        return None

    # dlc is None: this scheme checks nothing, not even the length.
    return E2EScheme("none", None, None, compute, apply, check, counter, MappingProxyType({}))


#: Scheme name -> factory. ``make_scheme(name, dlc, **options)`` is the front door.
SCHEMES: Mapping[str, SchemeFactory] = MappingProxyType({
    "crc8_j1850": SchemeFactory(
        "crc8_j1850", _build_crc8_j1850, ("checksum_byte", "counter_byte"),
        "CRC-8/SAE-J1850 over ID (2 bytes LE) + payload, 4-bit counter"),
    "toyota": SchemeFactory(
        "toyota", _build_toyota, (), "Toyota sum checksum (ID bytes + DLC + payload), no counter"),
    "autosar_p01": SchemeFactory(
        "autosar_p01", _build_autosar_p01,
        ("data_id", "data_id_mode", "crc_offset", "counter_offset", "data_id_nibble_offset", "data_length"),
        "AUTOSAR E2E profile 1: CRC-8/SAE-J1850 with a 16-bit Data ID, 4-bit counter 0..14",
        (("data_id", "the message's 16-bit Data ID"),)),
    "autosar_p02": SchemeFactory(
        "autosar_p02", _build_autosar_p02, ("data_id_list", "data_length"),
        "AUTOSAR E2E profile 2: CRC-8H2F with a Data ID per counter value, 4-bit counter",
        (("data_id_list", "16 Data IDs, one per counter value"),)),
    "autosar_p05": SchemeFactory(
        "autosar_p05", _build_autosar_p05, ("data_id", "offset", "data_length"),
        "AUTOSAR E2E profile 5: CRC-16/CCITT with a 16-bit Data ID, 8-bit counter",
        (("data_id", "the message's 16-bit Data ID"),)),
    "none": SchemeFactory("none", _build_none, (), "no protection, always accepted"),
})


def make_scheme(name: str, dlc: int, **options: Any) -> E2EScheme:
    """Build the scheme ``name`` for frames of length ``dlc``.

    :raises ValueError: unknown scheme name or option (the message lists the known
        ones), a required option missing, or an option or DLC out of range.
    """
    try:
        factory = SCHEMES[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown E2E scheme {name!r}; known schemes: {', '.join(SCHEMES)}") from None
    unknown = sorted(set(options) - set(factory.options))
    if unknown:
        known = ", ".join(factory.options) or "none"
        raise ValueError(f"E2E scheme {name!r} has no option {', '.join(map(repr, unknown))}; "
                         f"its options: {known}")
    for option, what in factory.required:
        if options.get(option) is None:
            raise ValueError(f"E2E scheme {name!r} needs option {option} ({what})")
    return factory.build(dlc, **options)


class E2EReceiver:
    """Checks one message's frames: DLC, checksum, then the counter's advance.

    The counter must advance by 1..``max_counter_delta`` (mod 16). The first frame
    after construction or :meth:`reset` accepts any counter. After a rejected frame:

    - BAD_DLC / BAD_CHECKSUM: the frame is not trusted, the reference counter is kept;
    - STALE_COUNTER (counter repeated): kept;
    - COUNTER_JUMP (good checksum, counter advanced too far, e.g. frames were lost):
      the new counter is adopted, so the stream resynchronises and the next
      in-sequence frame is accepted again.
    """

    __slots__ = ("_check", "_counter", "_frame_id", "_last", "_max_delta", "_modulus", "scheme")

    def __init__(self, scheme: E2EScheme, frame_id: int, max_counter_delta: int = 1) -> None:
        """:raises ValueError: ``max_counter_delta`` outside 1..modulus-1 for a counted scheme."""
        modulus = scheme.counter_modulus
        if not isinstance(max_counter_delta, int) or max_counter_delta < 1 or (
                modulus is not None and max_counter_delta >= modulus):
            limit = f"1..{modulus - 1}" if modulus else ">= 1"
            raise ValueError(f"max_counter_delta must be {limit}, got {max_counter_delta!r}")
        self.scheme = scheme
        self._frame_id = frame_id
        if scheme.checker is not None:
            self._check = scheme.checker(frame_id)
        else:
            check = scheme.check
            self._check = lambda data: check(frame_id, data)
        self._counter = scheme.counter if modulus is not None else None
        self._modulus = modulus or 1
        self._max_delta = max_counter_delta
        self._last: int | None = None

    @property
    def frame_id(self) -> int:
        """The frame ID this receiver checks."""
        return self._frame_id

    @property
    def last_counter(self) -> int | None:
        """The reference counter (None before the first accepted frame or after reset)."""
        return self._last

    def reset(self) -> None:
        """Forget the last counter (e.g. after a timeout); the next frame accepts any counter."""
        self._last = None

    def check(self, data: Bytes) -> E2EStatus:
        """Check one frame's payload and update the counter reference."""
        status = self._check(data)
        if status is not _OK or self._counter is None:
            return status
        value = self._counter(data)
        last = self._last
        self._last = value
        if last is None:
            return _OK
        delta = (value - last) % self._modulus
        if delta == 0:
            return _STALE_COUNTER
        if delta > self._max_delta:
            return _COUNTER_JUMP
        return _OK


class E2ESender:
    """Protects one message's outgoing frames: fills counter and checksum, then advances."""

    __slots__ = ("_dlc", "_frame_id", "_modulus", "_next", "_seal", "_sealed", "_succ", "scheme")

    #: Payloads whose protected frames :meth:`protect_cached` keeps (cleared when full).
    CACHE_SIZE = 4096

    def __init__(self, scheme: E2EScheme, frame_id: int, first_counter: int = 0) -> None:
        """:raises ValueError: ``first_counter`` outside the scheme's counter range."""
        modulus = scheme.counter_modulus
        if modulus is not None and not 0 <= first_counter < modulus:
            raise ValueError(f"first_counter must be in 0..{modulus - 1}, got {first_counter!r}")
        self.scheme = scheme
        self._frame_id = frame_id
        if scheme.sealer is not None:
            self._seal = scheme.sealer(frame_id)
        else:
            apply = scheme.apply

            def seal(payload: Bytes, counter: int | None) -> bytes:
                buf = bytearray(payload)
                apply(frame_id, buf, counter)
                return bytes(buf)

            self._seal = seal
        self._dlc = scheme.dlc
        self._modulus = modulus
        self._next = first_counter if modulus is not None else None
        # counter -> the next one (a lookup instead of a modulo per frame)
        self._succ = tuple((c + 1) % modulus for c in range(modulus)) if modulus is not None else None
        # payload -> its protected frame for each counter value, filled as they occur
        self._sealed: dict[bytes, list[bytes | None]] = {}

    @property
    def next_counter(self) -> int | None:
        """The counter the next :meth:`protect` writes (None without a counter)."""
        return self._next

    def protect(self, payload: Bytes) -> bytes:
        """Return ``payload`` with counter and checksum filled in; the counter wraps 15 -> 0.

        :raises ValueError: the payload's length is not the scheme's DLC.
        """
        if self._dlc is not None and len(payload) != self._dlc:
            raise ValueError(f"{self.scheme.name}: payload for 0x{self._frame_id:X} has "
                             f"{len(payload)} bytes, expected DLC {self._dlc}")
        counter = self._next
        data = self._seal(payload, counter)
        if counter is not None:
            self._next = self._succ[counter]  # type: ignore[index]
        return data

    def protect_cached(self, payload: bytes) -> bytes:
        """:meth:`protect`, remembering the result per payload and counter value.

        For messages whose payload mostly repeats: a repeated payload costs a
        dictionary lookup instead of a checksum (the frame for a payload and a
        counter value is always the same). ``payload`` must be ``bytes`` (the key).
        """
        counter = self._next
        sealed = self._sealed.get(payload)
        if sealed is None:
            if len(self._sealed) >= self.CACHE_SIZE:
                self._sealed.clear()
            sealed = self._sealed[payload] = [None] * (self._modulus or 1)
        data = sealed[counter or 0]
        if data is None:
            data = sealed[counter or 0] = self.protect(payload)  # advances the counter
        elif counter is not None:
            self._next = self._succ[counter]  # type: ignore[index]
        return data

    def give_back(self, data: Bytes) -> None:
        """Take back the counter of ``data``, the frame protected last, which never reached the bus.

        The next frame carries that counter again, so the counter advances exactly
        once per frame on the wire: frames a shell drops while its bus is down would
        otherwise make the receiver see a jump, or (after 15 of them) a repeat.

        :raises ValueError: ``data`` does not carry the counter protected last.
        """
        if self._next is None:
            return
        counter = self.scheme.counter(data)
        if counter is None or self._succ[counter] != self._next:  # type: ignore[index]
            raise ValueError(f"0x{self._frame_id:X}: counter {counter!r} of {bytes(data).hex()} is not the one "
                             f"protected last (next is {self._next})")
        self._next = counter
