"""Batch decoding with numpy: many payloads of one message at once, for offline work.

:class:`BatchDecoder` turns a 2-D ``uint8`` array (one row a frame) into one
array per signal with a handful of whole-array operations per signal and no
Python loop over frames. Row ``i`` of every array equals what
:meth:`DbcCodec.decode <dbw_bridge.codec.DbcCodec.decode>` returns for that
row, bit for bit: the same raw bits, the same sign extension, and the same
floating-point operations in the same order (``scale * raw + offset``,
integer arithmetic for integer scale and offset), so the same doubles.

Types, per signal:

* integer conversions: ``int64`` (``uint64`` for an unscaled unsigned 64-bit
  field; an ``object`` array of Python ints when the scaled range does not fit
  64 bits, as rarely happens with scaled 64-bit fields);
* float conversions and IEEE floats: ``float64``; a NaN payload decodes to NaN
  (16-bit floats keep their NaN payload bits where the scalar path gives the
  canonical NaN; every other value is bit-identical);
* value tables: raw ints, as the scalar decoder.

Multiplexed messages: a signal that is not on a row's page is masked
(``numpy.ma.MaskedArray``, mask True where absent); signals in every frame are
plain arrays. A row whose multiplexer value selects no page (the scalar decoder
raises for it, as cantools does) raises :class:`DecodeError` naming the rows,
or with ``unknown_page="mask"`` has every signal of that multiplexer's pages
masked.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbw_bridge.codec_compile import adds_offset, conversion_kind
from dbw_bridge.codec_layout import MessageLayout, PageNode, SignalLayout, network_msb
from dbw_bridge.errors import DecodeError

__all__ = ["BatchDecoder"]

_INT64 = (-(1 << 63), (1 << 63) - 1)
_FLOAT_VIEW = {16: (np.uint16, np.float16), 32: (np.uint32, np.float32)}


@dataclass(frozen=True, slots=True)
class _Field:
    """Where one signal's raw bits are: a 64-bit window, and for 9-byte fields the next byte."""

    window: tuple[int, str]  # (byte offset, "<" little-endian or ">" big-endian word)
    shift: int
    length: int
    extra_bits: int = 0  # bits taken from the byte after the window (fields spanning 9 bytes)


def _field(signal: SignalLayout, length: int) -> _Field:
    """The 64-bit window (inside the message's ``length`` bytes, or byte 0 of a shorter
    message padded to 8) a field is read from: byte 0 when it fits, else an offset
    aligned to 8 or 4 bytes, or the last window of the frame, if one holds the whole
    field (signals then share windows), else the field's first byte. A field that fits
    no window (58 to 64 bits, unaligned) takes its remaining bits from the next byte."""
    bits = signal.length
    little = signal.byte_order == "little_endian"
    first = signal.start if little else network_msb(signal)  # LE: bit number; BE: network bit
    first_byte = first // 8
    last_window = max(0, length - 8)
    for offset in (0, first_byte - first_byte % 8, first_byte - first_byte % 4, last_window, first_byte):
        lead = first - 8 * offset
        if offset <= last_window and 0 <= lead and lead + bits <= 64:
            if little:
                return _Field((offset, "<"), lead, bits)
            return _Field((offset, ">"), 64 - lead - bits, bits)
    lead = first - 8 * first_byte  # the field ends in byte first_byte + 8, inside the frame
    if little:
        return _Field((first_byte, "<"), lead, bits, lead + bits - 64)
    return _Field((first_byte, ">"), 0, bits, lead + bits - 64)


def _dtype(signal: SignalLayout) -> Any:
    """The result dtype: float64, int64, uint64 (unscaled unsigned 64-bit) or object (beyond 64 bits)."""
    kind = conversion_kind(signal)
    if signal.is_float or kind == "float":
        return np.float64
    if kind == "identity":
        return np.uint64 if signal.length == 64 and not signal.is_signed else np.int64
    low, high = _integer_range(signal)
    return np.int64 if _INT64[0] <= low and high <= _INT64[1] else object


def _integer_range(signal: SignalLayout) -> tuple[int, int]:
    """Bounds of raw * scale + offset over the field, and of raw * scale (exact ints)."""
    scale, offset = int(signal.scale), int(signal.offset)
    ends = [signal.raw_minimum * scale, signal.raw_maximum * scale]
    ends += [e + offset for e in ends]
    return min(ends), max(ends)  # type: ignore[type-var]


class BatchDecoder:
    """Vectorised decode of one message (built once per message, then called per batch)."""

    def __init__(self, layout: MessageLayout) -> None:
        self.layout = layout
        self._fields = {s.name: _field(s, layout.length) for s in layout.signals}
        self._dtypes = {s.name: _dtype(s) for s in layout.signals}

    def __call__(self, payloads: np.ndarray, *, unknown_page: str = "raise") -> dict[str, np.ndarray]:
        """One array per signal (layout order) for the rows of ``payloads``.

        :raises DecodeError: not a 2-D uint8 array, rows shorter than the
            message, or a multiplexer value without a page (``unknown_page="raise"``).
        :raises ValueError: ``unknown_page`` is neither "raise" nor "mask".
        """
        if unknown_page not in ("raise", "mask"):
            raise ValueError(f"unknown_page must be 'raise' or 'mask', got {unknown_page!r}")
        values, present, _ = self._decode(payloads, unknown_page == "raise")
        return _masked(values, present)

    def with_pages(self, payloads: np.ndarray) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """As ``self(payloads, unknown_page="mask")``, and a bool array: True for the rows whose
        multiplexer value selects no page (those :meth:`DbcCodec.decode` raises for).

        :raises DecodeError: not a 2-D uint8 array, or rows shorter than the message.
        """
        values, present, no_page = self._decode(payloads, False)
        return _masked(values, present), no_page

    def plain_pages(self, payloads: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        """:meth:`with_pages` without masked arrays: the plain arrays (any value where a signal is not on
        the row's page), per paged signal a bool array (True on the rows whose page carries it; signals in
        every frame are not in it), and the rows without a page. numpy.ma is never touched (its import
        and its per-array overhead are about 3 % of ``replay --decode-only``, ``tools/bench_replay``).

        :raises DecodeError: not a 2-D uint8 array, or rows shorter than the message.
        """
        return self._decode(payloads, False)

    def _decode(self, payloads: np.ndarray,
                strict: bool) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
        layout = self.layout
        where = f"message {layout.name} (id 0x{layout.frame_id:x})"
        if not isinstance(payloads, np.ndarray) or payloads.dtype != np.uint8 or payloads.ndim != 2:
            kind = f"{payloads.dtype} array of {payloads.ndim} dimensions" if isinstance(payloads, np.ndarray) \
                else type(payloads).__name__
            raise DecodeError(f"{where}: payloads must be a 2-D uint8 array (one row a frame), got {kind}")
        if payloads.shape[1] < layout.length:
            raise DecodeError(f"{where}: rows have {payloads.shape[1]} bytes, the message needs {layout.length}")
        words = _Words(payloads, layout.length)
        rows = payloads.shape[0]
        # The results of one dtype are the rows of one block, intermediates share one scratch
        # array: allocating and freeing an array per signal (below malloc's mmap threshold, so
        # trimmed and faulted in again) cost more than the arithmetic, 3x on 64-byte frames.
        scratch = np.empty(rows, dtype=np.uint64)
        blocks: dict[Any, np.ndarray] = {}
        for dtype in set(self._dtypes.values()) - {object}:
            count = sum(1 for d in self._dtypes.values() if d is dtype)
            blocks[dtype] = np.empty((count, rows), dtype=dtype)
        used = dict.fromkeys(blocks, 0)
        values = {}
        for signal in layout.signals:
            dtype = self._dtypes[signal.name]
            out = None
            if dtype is not object:
                out = blocks[dtype][used[dtype]]
                used[dtype] += 1
            values[signal.name] = self._physical(signal, words, scratch, out)
        no_page = np.zeros(rows, dtype=bool)
        present: dict[str, np.ndarray] = {}
        if layout.tree is not None and layout.tree.pages:
            self._pages(layout.tree, None, values, present, strict, (), no_page)
        return values, present, no_page

    # ---- per signal ----------------------------------------------------

    def _wide_raw(self, f: _Field, words: _Words) -> np.ndarray:
        """The unsigned raw value of a field spanning 9 bytes (a window and the byte after it)."""
        word = words.get(f.window)
        extra = words.byte(f.window[0] + 8)
        if f.window[1] == "<":  # low bits from the window, top bits from the next byte
            top = (extra & np.uint64((1 << f.extra_bits) - 1)) << np.uint64(64 - f.shift)
            raw = (word >> np.uint64(f.shift)) | top
            return raw & np.uint64((1 << f.length) - 1) if f.length < 64 else raw
        high_bits = f.length - f.extra_bits  # big-endian: high bits from the window, low from the next byte
        high = word & np.uint64((1 << high_bits) - 1)
        return (high << np.uint64(f.extra_bits)) | (extra >> np.uint64(8 - f.extra_bits))

    def _field_value(self, signal: SignalLayout, words: _Words, out: np.ndarray) -> np.ndarray:
        """The field as a number, written into ``out`` (uint64, one per row) when it is computed.

        Returns int64 (uint64 for a 64-bit unsigned field) or, for IEEE floats,
        float64; the array may be ``out`` itself or a view of a cached word:
        callers copy or write elsewhere before keeping it.
        """
        f = self._fields[signal.name]
        length = f.length
        if f.extra_bits:
            np.copyto(out, self._wide_raw(f, words))
            if signal.is_signed and not signal.is_float and length < 64:
                signed = out.view(np.int64)
                sign = np.int64(1 << (length - 1))
                np.bitwise_xor(signed, sign, out=signed)
                np.subtract(signed, sign, out=signed)
        else:
            word = words.get(f.window)
            lift = 64 - f.shift - length  # a left shift by ``lift`` puts the field at the top
            if signal.is_signed and not signal.is_float:
                if length == 64:
                    return word.view(np.int64)
                np.left_shift(word, np.uint64(lift), out=out)
                signed = out.view(np.int64)
                return np.right_shift(signed, np.int64(64 - length), out=signed)
            if f.shift == 0:
                if length == 64:
                    return word if not signal.is_float else word.view(np.float64)
                np.bitwise_and(word, np.uint64((1 << length) - 1), out=out)
            elif lift == 0:
                np.right_shift(word, np.uint64(f.shift), out=out)
            else:
                np.left_shift(word, np.uint64(lift), out=out)
                np.right_shift(out, np.uint64(64 - length), out=out)
        if signal.is_float:
            if length == 64:
                return out.view(np.float64)
            unsigned, half = _FLOAT_VIEW[length]
            with np.errstate(invalid="ignore"):  # a signalling NaN widens quietly, as in C
                return out.astype(unsigned).view(half).astype(np.float64)
        if signal.is_signed:
            return out.view(np.int64)
        return out if length == 64 else out.view(np.int64)  # below 2**63: the same numbers

    def _physical(self, signal: SignalLayout, words: _Words, scratch: np.ndarray,
                  out: np.ndarray | None) -> np.ndarray:
        """The signal's physical values, into ``out`` (its row of the dtype's block; None for object)."""
        kind = conversion_kind(signal)
        if kind == "identity" and not signal.is_float:
            value = self._field_value(signal, words, out.view(np.uint64))  # type: ignore[union-attr]
            if value.base is not out.base or value.ctypes.data != out.ctypes.data:  # type: ignore[union-attr]
                np.copyto(out, value, casting="unsafe")  # a view of a cached word: keep a copy
            return out  # type: ignore[return-value]
        value = self._field_value(signal, words, scratch)
        if out is None:  # integer scaling beyond 64 bits: exact Python ints, as the scalar path
            return value.astype(object) * int(signal.scale) + int(signal.offset)
        if kind == "identity":  # an IEEE float as it is
            np.copyto(out, value)
            return out
        if kind == "integer":
            np.multiply(value, int(signal.scale), out=out, casting="unsafe")
            if signal.offset:
                np.add(out, int(signal.offset), out=out)
            return out
        scale = signal.scale
        if type(scale) is int and not signal.is_float:
            # an integer scale with a fractional offset: the scalar code multiplies the ints exactly
            # (``3 * raw + 0.5``), so one rounding, to the nearest double, before the offset is added
            ends = (signal.raw_minimum * scale, signal.raw_maximum * scale)
            exact = _INT64[0] <= min(ends) and max(ends) <= _INT64[1]
            product = value.astype(np.int64) * scale if exact else value.astype(object) * scale
            np.copyto(out, product, casting="unsafe")
            np.add(out, np.float64(signal.offset), out=out)
            return out
        # scale * raw (+ offset) in float64, as the scalar code: the int -> double conversion
        # happens inside the multiply, then the same IEEE product and sum
        with np.errstate(over="ignore", invalid="ignore"):
            np.multiply(value, np.float64(signal.scale), out=out)
            if adds_offset(signal):
                np.add(out, np.float64(signal.offset), out=out)
        return out

    # ---- pages ---------------------------------------------------------

    def _pages(self, node: PageNode, parent: np.ndarray | None, values: Mapping[str, np.ndarray],
               present: dict[str, np.ndarray], strict: bool, path: tuple[str, ...], no_page: np.ndarray) -> None:
        for mux_name, pages in node.pages.items():
            mux = self.layout.signal(mux_name)
            key = values[mux_name]
            if conversion_kind(mux) == "float":
                key = np.trunc(key)  # int() of the physical value, as cantools
            here = parent if parent is not None else np.ones(len(key), dtype=bool)
            covered = np.zeros(len(key), dtype=bool)
            for value, page in pages.items():
                on_page = here & (key == value)
                covered |= on_page
                for s in page.signals:
                    present[s.name] = present[s.name] | on_page if s.name in present else on_page
                if page.pages:
                    self._pages(page, on_page, values, present, strict, (*path, f"{mux_name}={value}"), no_page)
            missing = here & ~covered
            no_page |= missing
            if strict and missing.any():
                rows = np.flatnonzero(missing)
                shown = ", ".join(f"{r} ({mux_name}={key[r].item()!r})" for r in rows[:5])
                more = f" and {len(rows) - 5} more" if len(rows) > 5 else ""
                place = f", page {'/'.join(path)}" if path else ""
                raise DecodeError(
                    f"message {self.layout.name} (id 0x{self.layout.frame_id:x}){place}: multiplexer "
                    f"{mux_name} selects no page in row(s) {shown}{more} "
                    f"(pages: {', '.join(map(str, sorted(pages)))}); pass unknown_page='mask' to mask them"
                )


def _masked(values: dict[str, np.ndarray], present: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The public form: a paged signal as a masked array (masked where not on the row's page)."""
    if not present:
        return values
    return {name: np.ma.MaskedArray(column, mask=~present[name]) if name in present else column
            for name, column in values.items()}


class _Words:
    """64-bit words of the payload rows at byte offsets, each computed once per batch.

    Read straight from the caller's array (no copy) unless the message is
    shorter than 8 bytes (then its rows are padded to 8) or the rows are not
    contiguous in memory.
    """

    def __init__(self, payloads: np.ndarray, length: int) -> None:
        if length < 8 or payloads.strides[1] != 1:
            padded = np.zeros((payloads.shape[0], max(8, length)), dtype=np.uint8)
            padded[:, :length] = payloads[:, :length]
            payloads = padded
        self._rows = payloads
        self._cache: dict[tuple[int, str], np.ndarray] = {}

    def get(self, window: tuple[int, str]) -> np.ndarray:
        word = self._cache.get(window)
        if word is None:
            offset, order = window
            source = self._rows[:, offset:offset + 8]
            word = self._cache[window] = np.ascontiguousarray(source.view(f"{order}u8")[:, 0], dtype=np.uint64)
        return word

    def byte(self, offset: int) -> np.ndarray:
        return self._rows[:, offset].astype(np.uint64)
