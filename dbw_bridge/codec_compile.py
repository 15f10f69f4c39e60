"""Layouts to Python source to functions: the codec's generated decode and encode.

For every message one ``decode(data)`` and one ``encode(values)`` are written
as Python source and compiled once, so a frame costs one call:

* classic frames (up to 8 bytes) read the payload as one or two integers
  (``int.from_bytes``) and cut the signals out with shifts and masks, sign
  extension by arithmetic; IEEE floats are unpacked with ``struct``;
* longer (CAN FD) frames let ``bitstruct.c`` (the C extension cantools itself
  decodes with) cut out and sign-extend every field in one call per byte
  order: on 24- and 64-byte frames with 20-60 signals that is 1.4-1.9x faster
  than shifting 192- to 512-bit integers (measured with tools/bench_codec);
* dicts of more than 16 signals are filled from a template copy, which beats
  a dict display of that size;
* scaling uses the same expressions as cantools' conversions, so values are
  bit-identical with ``cantools`` (``decode_choices=False``);
* a multiplexed message dispatches on the multiplexer's value through a dict
  of one function per page, each returning the whole page as one dict
  (nested multiplexers dispatch again inside their page).

Encoding never uses bitstruct: range checks, cantools' rounding, then the raw
values are shifted into one integer per byte order. Any bad input raises
inside the generated code and a slow path (:func:`make_explain`) finds the
first bad input and names it.
"""

from __future__ import annotations

import linecache
import math
import re
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from dbw_bridge.codec_layout import (
    MessageLayout,
    PageNode,
    SignalLayout,
    did_you_mean,
    network_msb,
    shift_in_word,
)
from dbw_bridge.errors import DecodeError, EncodeError

__all__ = ["Compiled", "RANGE_TOLERANCE", "compile_message", "conversion_kind", "range_bounds", "to_raw"]

Decoder = Callable[[bytes], dict[str, float | int]]
Encoder = Callable[[Mapping[str, float | int]], bytes]

#: Relative slack on the range check, in units of the signal's scale: the same
#: tolerance cantools' strict encode allows, so that e.g. 655.35 with scale
#: 0.01 is in range despite binary floating point.
RANGE_TOLERANCE = 1e-6

#: Dicts of more signals than this are built by copying a template and storing
#: into it, which beats a dict display of that size (measured on 20-60 signals).
_DISPLAY_LIMIT = 16

_FLOAT_FORMAT = {16: "e", 32: "f", 64: "d"}

Conversion = Literal["identity", "integer", "float"]


@dataclass(frozen=True, slots=True)
class Compiled:
    """What the codec keeps per message: layout, generated functions, source."""

    layout: MessageLayout
    decode: Decoder
    encode: Encoder
    source: str


class _Reject(Exception):
    """Internal: the fast encode path saw a bad value; the slow path explains it."""


# --------------------------------------------------------------------------
# Conversions (cantools' rules)
# --------------------------------------------------------------------------


def conversion_kind(signal: SignalLayout) -> Conversion:
    """Classify scale/offset the way cantools does, so arithmetic and types match.

    cantools keeps integer arithmetic for integer scale and offset unless the
    signal is an IEEE float.
    """
    if signal.scale == 1 and signal.offset == 0:
        return "identity"
    if not signal.is_float and float(signal.scale).is_integer() and float(signal.offset).is_integer():
        return "integer"
    return "float"


def _num(value: float) -> str:
    """A literal that evaluates to exactly ``value`` (repr round-trips floats)."""
    return repr(value)


def adds_offset(signal: SignalLayout) -> bool:
    """Whether the float conversion adds the offset (``scale * raw + offset``).

    Adding 0 to ``scale * int`` with a positive scale changes nothing (no -0.0
    can arise), so it is left out; cantools always adds it, to the same result.
    """
    return not (signal.offset == 0 and signal.scale > 0 and not signal.is_float)


def physical_expr(signal: SignalLayout, raw: str) -> str:
    """Python expression for the physical value of the raw value ``raw`` (cantools' arithmetic)."""
    kind = conversion_kind(signal)
    if kind == "identity":
        return raw
    if kind == "integer":
        scale, offset = int(signal.scale), int(signal.offset)
        expr = raw if scale == 1 else f"{raw} * {scale}"
        return expr if offset == 0 else f"{expr} + {offset}"
    # scale * raw, not raw * scale: the same IEEE product (multiplication commutes), but
    # float.__mul__ takes the int directly where int.__mul__ would return NotImplemented first
    expr = f"{_num(signal.scale)} * {raw}"
    return f"{expr} + {_num(signal.offset)}" if adds_offset(signal) else expr


def range_bounds(signal: SignalLayout) -> tuple[float | None, float | None]:
    """Physical bounds with cantools' tolerance, exactly as the check compares them."""
    tolerance = abs(signal.scale) * RANGE_TOLERANCE
    low = None if signal.minimum is None else signal.minimum - tolerance
    high = None if signal.maximum is None else signal.maximum + tolerance
    return low, high


def to_raw(signal: SignalLayout, value: float) -> int | float:
    """Physical to raw, with cantools' rounding (slow path and load-time checks)."""
    kind = conversion_kind(signal)
    if signal.is_float:
        return value if kind == "identity" else (value - signal.offset) / signal.scale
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
    low, high = range_bounds(signal)
    if low is None or high is None or conversion_kind(signal) == "integer":
        return True
    if not (math.isfinite(low) and math.isfinite(high)):
        return True
    ends = (to_raw(signal, low), to_raw(signal, high))
    return not all(signal.raw_minimum <= r <= signal.raw_maximum for r in ends)


def page_key_expr(signal: SignalLayout, physical: str) -> str:
    """The page a multiplexer value selects: ``int()`` of the physical value, as cantools."""
    return physical if conversion_kind(signal) != "float" else f"int({physical})"


# --------------------------------------------------------------------------
# Slow paths: exact reference arithmetic for error messages
# --------------------------------------------------------------------------


def raw_of(signal: SignalLayout, data: bytes, length: int) -> int | float:
    """The signal's raw value in ``data`` (integers; IEEE floats unpacked)."""
    word = int.from_bytes(data[:length], "little" if signal.byte_order == "little_endian" else "big")
    raw = (word >> shift_in_word(signal, length)) & ((1 << signal.length) - 1)
    if signal.is_float:
        fmt = "<" + _FLOAT_FORMAT[signal.length]
        return struct.unpack(fmt, raw.to_bytes(signal.length // 8, "little"))[0]
    if signal.is_signed and raw >> (signal.length - 1):
        raw -= 1 << signal.length
    return raw


def physical_of(signal: SignalLayout, raw: int | float) -> int | float:
    """Physical value of ``raw`` (the generated expressions, evaluated once)."""
    return eval(physical_expr(signal, "raw"), {"__builtins__": {}}, {"raw": raw})  # noqa: S307


def page_name(path: tuple[tuple[str, int], ...]) -> str:
    """``"page SEL=1"``, ``"page S0=0/S1=2"`` for nested multiplexers."""
    return "page " + "/".join(f"{m}={v}" for m, v in path)


# --------------------------------------------------------------------------
# Decode generation
# --------------------------------------------------------------------------


def _use_bitstruct(layout: MessageLayout) -> bool:
    """bitstruct for CAN FD payloads, int.from_bytes (and struct for floats) for classic frames."""
    return layout.length > 8


def _int_decode_expr(signal: SignalLayout, length: int, src: _Source | None = None) -> str:
    """Physical value from the frame integers ``le`` / ``be``.

    An IEEE float is unpacked with ``struct``: straight from ``data`` when it
    is byte-aligned, else from its bits.
    """
    word = "le" if signal.byte_order == "little_endian" else "be"
    shift = shift_in_word(signal, length)
    raw = word if shift == 0 else f"({word} >> {shift})"
    if shift + signal.length < 8 * length:
        raw = f"({raw} & {(1 << signal.length) - 1})"
    if signal.is_float:
        assert src is not None
        code = _FLOAT_FORMAT[signal.length]
        if signal.byte_order == "little_endian" and signal.start % 8 == 0:
            unpack = src.add(struct.Struct("<" + code).unpack_from, "F")
            return physical_expr(signal, f"{unpack}(data, {signal.start // 8})[0]")
        if signal.byte_order == "big_endian" and network_msb(signal) % 8 == 0:
            unpack = src.add(struct.Struct(">" + code).unpack_from, "F")
            return physical_expr(signal, f"{unpack}(data, {network_msb(signal) // 8})[0]")
        unpack = src.add(struct.Struct("<" + code).unpack, "F")
        return physical_expr(signal, f"{unpack}({raw}.to_bytes({signal.length // 8}, 'little'))[0]")
    if signal.is_signed:
        sign = 1 << (signal.length - 1)
        raw = f"(({raw} ^ {sign}) - {sign})"
    return physical_expr(signal, raw)


def _bitstruct_format(signals: list[SignalLayout], length: int, order: str) -> tuple[str, list[str]]:
    """bitstruct format and field names for the signals of one byte order (cantools' layout).

    Big-endian fields are read from the payload in network order; little-endian
    fields from the reversed payload, where they are big-endian bit fields too.
    """
    def kind(s: SignalLayout) -> str:
        return ("f" if s.is_float else "s" if s.is_signed else "u") + str(s.length)

    total = 8 * length
    items: list[str] = []
    names: list[str] = []
    if order == "big_endian":
        position = 0
        for s in sorted(signals, key=network_msb):
            msb = network_msb(s)
            if msb > position:
                items.append(f"p{msb - position}")
            items.append(kind(s))
            names.append(s.name)
            position = msb + s.length
        if position < total:
            items.append(f"p{total - position}")
    else:
        end = total
        for s in sorted(signals, key=lambda s: -s.start):
            pad = end - (s.start + s.length)
            if pad > 0:
                items.append(f"p{pad}")
            items.append(kind(s))
            names.append(s.name)
            end = s.start
        if end > 0:
            items.append(f"p{end}")
    return "".join(items), names


class _Source:
    """Collects generated lines and the objects their namespace needs."""

    def __init__(self, layout: MessageLayout, ident: str) -> None:
        self.layout = layout
        self.ident = ident
        self.lines: list[str] = []
        self.ns: dict[str, Any] = {}
        self.count = 0
        self._functions: dict[tuple[str, tuple[str, ...]], str] = {}

    def name(self, prefix: str) -> str:
        self.count += 1
        return f"_{prefix}{self.count}"

    def add(self, value: Any, prefix: str) -> str:
        key = self.name(prefix)
        self.ns[key] = value
        return key

    def emit(self, *lines: str) -> None:
        self.lines.extend(lines)

    def function(self, prefix: str, signature: str, body: list[str]) -> str:
        """Emit ``def <name><signature>`` with ``body`` once; identical pages share it."""
        key = (signature, tuple(body))
        name = self._functions.get(key)
        if name is None:
            name = self._functions[key] = self.name(prefix)
            self.emit(f"def {name}{signature}", *body, "")
        return name


def _dict_lines(src: _Source, items: list[tuple[str, str]], indent: str, target: str | None) -> list[str]:
    """Lines that build the dict of ``items`` (name, expression) in order.

    ``target`` None: ``return {...}``; else assign it to ``target``.
    """
    lead = f"{indent}return " if target is None else f"{indent}{target} = "
    if not items:
        return [lead + "{}"]
    if len(items) <= _DISPLAY_LIMIT:
        out = [lead + "{"]
        out.extend(f"{indent}    {name!r}: {expr}," for name, expr in items)
        out.append(f"{indent}}}")
        return out
    template = src.add(dict.fromkeys(name for name, _ in items), "T")
    var = target or "_d"
    out = [f"{indent}{var} = {template}.copy()"]
    out.extend(f"{indent}{var}[{name!r}] = {expr}" for name, expr in items)
    if target is None:
        out.append(f"{indent}return {var}")
    return out


def _gen_decode(src: _Source) -> None:
    layout = src.layout
    n = layout.length
    tree = layout.tree or PageNode(layout.signals, {})
    bitstruct_path = _use_bitstruct(layout)
    has_le = any(s.byte_order == "little_endian" for s in layout.signals)
    has_be = any(s.byte_order == "big_endian" for s in layout.signals)

    if bitstruct_path:
        def unit(signals: tuple[SignalLayout, ...], indent: str) -> tuple[list[str], dict[str, str]]:
            """Unpack lines for ``signals`` and {name: physical expression}."""
            lines: list[str] = []
            exprs: dict[str, str] = {}
            for order, arg, letter in (("big_endian", "data", "b"), ("little_endian", "rdata", "l")):
                chosen = [s for s in signals if s.byte_order == order]
                if not chosen:
                    continue
                fmt, names = _bitstruct_format(chosen, n, order)
                import bitstruct.c  # the C extension cantools decodes with; CAN FD only (3 ms of start-up)

                unpack = src.add(bitstruct.c.compile(fmt).unpack, "U")
                variables = [f"{letter}{i}" for i in range(len(names))]
                lines.append(f"{indent}{', '.join(variables)}, = {unpack}({arg})")
                by_name = {s.name: s for s in chosen}
                for var, name in zip(variables, names):
                    exprs[name] = physical_expr(by_name[name], var)
            return lines, exprs
        args = "data, rdata"
    else:
        def unit(signals: tuple[SignalLayout, ...], indent: str) -> tuple[list[str], dict[str, str]]:
            return [], {s.name: _int_decode_expr(s, n, src) for s in signals}
        args = "data, le, be"

    def key_of(signal: SignalLayout, exprs: dict[str, str]) -> str:
        return page_key_expr(signal, exprs[signal.name])

    def page_function(node: PageNode, prefix: tuple[SignalLayout, ...]) -> str:
        """Source of one page's function (its nested pages first); returns its name."""
        signals = prefix + node.signals
        nested = {m: _page_table(m, pages) for m, pages in node.pages.items()}
        lines, exprs = unit(signals, "    ")
        body = list(lines)
        items = [(s.name, exprs[s.name]) for s in signals]
        if not nested:
            body.extend(_dict_lines(src, items, "    ", None))
        else:
            body.extend(_dict_lines(src, items, "    ", "d"))
            for mux_name, table in nested.items():
                mux = layout.signal(mux_name)
                body.append(f"    d.update({table}[{key_of(mux, exprs)}]({args}))")
            body.append("    return d")
        return src.function("page", f"({args}):", body)

    def _page_table(mux: str, pages: Mapping[int, PageNode], prefix: tuple[SignalLayout, ...] = ()) -> str:
        entries = {value: page_function(node, prefix) for value, node in pages.items()}
        table = src.name("P")
        src.emit(f"{table} = {{{', '.join(f'{v!r}: {f}' for v, f in entries.items())}}}", "")
        return table

    head = [f"def decode_{src.ident}(data, _fb=int.from_bytes):"]
    if bitstruct_path:
        head.append(f"    if len(data) != {n} or data.__class__ is not bytes:")
    else:
        head.append(f"    if len(data) != {n}:")
    head.append("        data = _fit(data)")

    if not tree.pages:  # not multiplexed: one unit
        if bitstruct_path:
            if has_le:
                head.append("    rdata = data[::-1]")
            lines, exprs = unit(tree.signals, "    ")
            head.extend(lines)
        else:
            exprs = {s.name: _int_decode_expr(s, n, src) for s in tree.signals}
            used = " ".join(exprs.values())
            if re.search(r"\ble\b", used):
                head.append("    le = _fb(data, 'little')")
            if re.search(r"\bbe\b", used):
                head.append("    be = _fb(data, 'big')")
        head.extend(_dict_lines(src, [(s.name, exprs[s.name]) for s in tree.signals], "    ", None))
        src.emit(*head, "")
        return

    # Multiplexed: the first root multiplexer's pages carry the root signals too.
    tables = []
    for i, (mux_name, pages) in enumerate(tree.pages.items()):
        tables.append((mux_name, _page_table(mux_name, pages, tree.signals if i == 0 else ())))
    root_muxes = [layout.signal(m) for m, _ in tables]
    if bitstruct_path:
        head.append("    rdata = data[::-1]" if has_le else "    rdata = None")
        for order, word in (("little_endian", "le"), ("big_endian", "be")):
            if any(m.byte_order == order for m in root_muxes):
                head.append(f"    {word} = _fb(data, {order.split('_')[0]!r})")
    else:
        head.append("    le = _fb(data, 'little')" if has_le else "    le = 0")
        head.append("    be = _fb(data, 'big')" if has_be else "    be = 0")
    head.append("    try:")
    for i, (mux, (_, table)) in enumerate(zip(root_muxes, tables)):
        key = page_key_expr(mux, _int_decode_expr(mux, n, src))
        call = f"{table}[{key}]({args})"
        head.append(f"        d = {call}" if i == 0 else f"        d.update({call})")
    head.append("    except KeyError:")
    head.append("        _nopage(data)")
    head.append("    return d")
    src.emit(*head, "")


# --------------------------------------------------------------------------
# Encode generation
# --------------------------------------------------------------------------


def _encode_lines(src: _Source, index: int, signal: SignalLayout) -> list[str]:
    x, r = f"x{index}", f"r{index}"
    lines = [f"{x} = values[{signal.name!r}]"]
    low, high = range_bounds(signal)
    if low is not None and high is not None:
        lines.append(f"if not ({_num(low)} <= {x} <= {_num(high)}): raise _Reject")
    elif low is not None:
        lines.append(f"if not ({_num(low)} <= {x}): raise _Reject")
    elif high is not None:
        lines.append(f"if not ({x} <= {_num(high)}): raise _Reject")
    kind = conversion_kind(signal)
    if signal.is_float:
        shifted = x if signal.offset == 0 else f"({x} - {_num(signal.offset)})"
        lines.append(f"{r} = {x}" if kind == "identity" else f"{r} = {shifted} / {_num(signal.scale)}")
        # never send NaN or infinity; a finite value beyond the format's range raises in pack
        lines.append(f"if not (-_inf < {r} < _inf): raise _Reject")
        pack = src.add(struct.Struct("<" + _FLOAT_FORMAT[signal.length]).pack, "F")
        lines.append(f"{r} = _fb({pack}({r}), 'little')")
        return lines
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
        lines.append(f"if not ({signal.raw_minimum} <= {r} <= {signal.raw_maximum}): raise _Reject")
    return lines


def _placed(index: int, signal: SignalLayout, length: int) -> str:
    r = f"r{index}"
    if signal.is_signed and not signal.is_float:
        r = f"({r} & {(1 << signal.length) - 1})"
    shift = shift_in_word(signal, length)
    return r if shift == 0 else f"({r} << {shift})"


def _words(src_index: dict[str, int], signals: tuple[SignalLayout, ...], length: int) -> tuple[str, str]:
    le = [_placed(src_index[s.name], s, length) for s in signals if s.byte_order == "little_endian"]
    be = [_placed(src_index[s.name], s, length) for s in signals if s.byte_order == "big_endian"]
    return (" | ".join(le) or "0"), (" | ".join(be) or "0")


def _gen_encode(src: _Source) -> None:
    layout = src.layout
    n = layout.length
    tree = layout.tree or PageNode(layout.signals, {})
    index = {s.name: i for i, s in enumerate(layout.signals)}
    head = f"def encode_{src.ident}(values, _fb=int.from_bytes, round=round, divmod=divmod):"

    def frame_expr(le: str, be: str) -> str:
        has_le = le != "0"
        has_be = be != "0"
        if has_le and has_be:
            return f"(({le}) | _fb(({be}).to_bytes({n}, 'big'), 'little')).to_bytes({n}, 'little')"
        if has_be:
            return f"({be}).to_bytes({n}, 'big')"
        if has_le:
            return f"({le}).to_bytes({n}, 'little')"
        return repr(bytes(n))

    if not layout.signals:
        src.emit(head, "    if values: _explain(values, None)", f"    return {bytes(n)!r}", "")
        return

    def signal_lines(signals: tuple[SignalLayout, ...], indent: str) -> list[str]:
        return [f"{indent}{line}" for s in signals for line in _encode_lines(src, index[s.name], s)]

    def key_line(mux: SignalLayout, indent: str, table: str, suffix: str) -> list[str]:
        key = page_key_expr(mux, physical_expr(mux, f"r{index[mux.name]}"))
        return [f"{indent}le{suffix}, be{suffix}, n{suffix} = {table}[{key}](values)"]

    def page_function(node: PageNode) -> str:
        nested = {m: table_of(pages) for m, pages in node.pages.items()}
        body = signal_lines(node.signals, "    ")
        le, be = _words(index, node.signals, n)
        count = str(len(node.signals))
        for j, (mux_name, table) in enumerate(nested.items()):
            body.extend(key_line(layout.signal(mux_name), "    ", table, str(j)))
            le, be, count = f"{le} | le{j}", f"{be} | be{j}", f"{count} + n{j}"
        body.append(f"    return ({le}), ({be}), {count}")
        return src.function("epage", "(values, _fb=int.from_bytes, round=round, divmod=divmod):", body)

    def table_of(pages: Mapping[int, PageNode]) -> str:
        entries = {value: page_function(node) for value, node in pages.items()}
        table = src.name("E")
        src.emit(f"{table} = {{{', '.join(f'{v!r}: {f}' for v, f in entries.items())}}}", "")
        return table

    tables = {m: table_of(pages) for m, pages in tree.pages.items()}
    has_le = any(s.byte_order == "little_endian" for s in layout.signals)
    has_be = any(s.byte_order == "big_endian" for s in layout.signals)
    body = [head, "    try:"]
    if not tables:
        body.append(f"        if len(values) != {len(tree.signals)}: raise _Reject")
    body.extend(signal_lines(tree.signals, "        "))
    le, be = _words(index, tree.signals, n)
    count = str(len(tree.signals))
    for j, (mux_name, table) in enumerate(tables.items()):
        body.extend(key_line(layout.signal(mux_name), "        ", table, str(j)))
        le, be, count = f"{le} | le{j}", f"{be} | be{j}", f"{count} + n{j}"
    if tables:
        body.append(f"        if len(values) != {count}: raise _Reject")
    body.append(f"        return {frame_expr(le if has_le else '0', be if has_be else '0')}")
    body.append("    except Exception as error:")
    body.append("        _explain(values, error)")
    body.append("        raise")
    src.emit(*body, "")


# --------------------------------------------------------------------------
# Slow paths behind the generated code
# --------------------------------------------------------------------------


def _where(layout: MessageLayout) -> str:
    return f"message {layout.name} (id 0x{layout.frame_id:x})"


def _pages_text(pages: Mapping[int, PageNode]) -> str:
    return ", ".join(str(v) for v in sorted(pages)) or "none"


def required_signals(
    layout: MessageLayout, values: Mapping[str, Any]
) -> tuple[dict[str, tuple[tuple[str, int], ...]], str | None]:
    """The signals an encode of ``values`` needs, each with its page path.

    Follows the multiplexers' values in ``values``; the second item is a
    problem (a multiplexer missing or selecting no page), else None.
    """
    needed: dict[str, tuple[tuple[str, int], ...]] = {}

    def visit(node: PageNode, path: tuple[tuple[str, int], ...]) -> str | None:
        for s in node.signals:
            needed[s.name] = path
        for mux_name, pages in node.pages.items():
            mux = layout.signal(mux_name)
            where = f", {page_name(path)}" if path else ""
            if mux_name not in values:
                return (f"{where}: missing signal(s) {mux_name} (the multiplexer; "
                        f"its pages: {_pages_text(pages)})")
            value = values[mux_name]
            try:
                key = int(physical_of(mux, to_raw(mux, value)))
            except (TypeError, ValueError, OverflowError):
                return None  # the value check names it
            if key not in pages:
                return (f"{where}: multiplexer {mux_name} value {value!r} selects no page "
                        f"(pages: {_pages_text(pages)})")
            problem = visit(pages[key], (*path, (mux_name, key)))
            if problem:
                return problem
        return None

    problem = visit(layout.tree or PageNode(layout.signals, {}), ())
    return needed, problem


def _home_pages(layout: MessageLayout, name: str) -> str:
    chain = layout.selectors(name)
    if not chain:
        return "every frame"
    return "/".join(f"{m}={'|'.join(map(str, ids))}" for m, ids in chain)


def make_explain(layout: MessageLayout) -> Callable[[Any, BaseException | None], None]:
    """The slow path behind a rejected encode: find the first bad input, name it."""

    def explain(values: Any, error: BaseException | None) -> None:
        where = _where(layout)
        if not isinstance(values, Mapping):
            raise EncodeError(
                f"{where}: values must be a mapping of signal name to number, "
                f"got {type(values).__name__}"
            ) from None
        names = layout.signal_names
        unknown = [k for k in values if k not in layout._by_name]
        if unknown:
            hints = "".join(did_you_mean(str(k), names) for k in unknown[:1])
            raise EncodeError(f"{where}: unknown signal(s) {', '.join(map(repr, unknown))}{hints}") from None
        # the multiplexers first: they decide which signals are needed
        muxes = [layout.signal(m) for m in layout.multiplexers if m in values]
        for signal in muxes:
            _check_value(where, signal, values[signal.name])
        needed, problem = required_signals(layout, values)
        if problem:
            raise EncodeError(f"{where}{problem}") from None
        foreign = [k for k in values if k not in needed]
        if foreign:
            first = foreign[0]
            raise EncodeError(
                f"{where}: signal(s) {', '.join(foreign)} not on the selected page "
                f"({_selected(layout, values)}); {first} is on {_home_pages(layout, first)}"
            ) from None
        missing = [k for k in needed if k not in values]
        if missing:
            path = needed[missing[0]]
            context = f", {page_name(path)}" if path else ""
            raise EncodeError(f"{where}{context}: missing signal(s) {', '.join(missing)}") from None
        for name in needed:
            _check_value(where, layout.signal(name), values[name])
        raise EncodeError(f"{where}: cannot encode {dict(values)!r}: {error}") from None

    return explain


def _selected(layout: MessageLayout, values: Mapping[str, Any]) -> str:
    parts = [f"{m}={values[m]!r}" for m in layout.multiplexers if m in values]
    return "page " + "/".join(parts) if parts else "no multiplexer value given"


def _check_value(where: str, signal: SignalLayout, value: Any) -> None:
    prefix = f"{where}, signal {signal.name}: value {value!r}"
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            value = float(value)  # numpy scalars and the like
        except (TypeError, ValueError):
            raise EncodeError(f"{prefix} is not a number") from None
    if not math.isfinite(value):
        raise EncodeError(f"{prefix} is not finite") from None
    low, high = range_bounds(signal)
    if (low is not None and not low <= value) or (high is not None and not value <= high):
        raise EncodeError(
            f"{prefix} is outside [{signal.minimum}, {signal.maximum}]"
            f"{' ' + signal.unit if signal.unit else ''}"
        ) from None
    raw = to_raw(signal, value)
    if signal.is_float:
        if not math.isfinite(raw):
            raise EncodeError(f"{prefix} gives raw {raw}, not a finite number") from None
        try:
            struct.pack("<" + _FLOAT_FORMAT[signal.length], raw)
        except OverflowError:
            raise EncodeError(
                f"{prefix} gives raw {raw}, outside the range of a {signal.length}-bit IEEE float"
            ) from None
        return
    if not signal.raw_minimum <= raw <= signal.raw_maximum:
        kind = "signed" if signal.is_signed else "unsigned"
        raise EncodeError(
            f"{prefix} gives raw {raw}, outside the {signal.length}-bit {kind} "
            f"field [{signal.raw_minimum}, {signal.raw_maximum}]"
        ) from None


def _make_fit(layout: MessageLayout) -> Callable[[bytes], bytes]:
    def fit(data: bytes) -> bytes:
        if len(data) < layout.length:
            raise DecodeError(
                f"{_where(layout)}: payload has {len(data)} bytes, the message needs {layout.length}"
            )
        return bytes(data[: layout.length])

    return fit


def _make_nopage(layout: MessageLayout) -> Callable[[bytes], None]:
    """The slow path behind a multiplexer value without a page: name it, as cantools refuses it."""

    def nopage(data: bytes) -> None:
        def visit(node: PageNode, path: tuple[tuple[str, int], ...]) -> None:
            for mux_name, pages in node.pages.items():
                mux = layout.signal(mux_name)
                key = int(physical_of(mux, raw_of(mux, data, layout.length)))
                if key not in pages:
                    where = f", {page_name(path)}" if path else ""
                    raise DecodeError(
                        f"{_where(layout)}{where}: multiplexer {mux_name} value {key} selects no page "
                        f"(pages: {_pages_text(pages)})"
                    )
                visit(pages[key], (*path, (mux_name, key)))

        visit(layout.tree or PageNode(layout.signals, {}), ())
        raise AssertionError("no missing page found")  # pragma: no cover - generated code and tree disagree

    return nopage


def compile_message(layout: MessageLayout, ident: str) -> Compiled:
    """Generate, compile and bind the decode and encode functions of one message."""
    src = _Source(layout, ident)
    _gen_decode(src)
    _gen_encode(src)
    source = "\n".join(src.lines)
    filename = f"<dbw_bridge.codec {layout.name}>"
    linecache.cache[filename] = (len(source), None, source.splitlines(True), filename)
    namespace: dict[str, Any] = {
        "__builtins__": {"round": round, "divmod": divmod, "len": len, "int": int, "bytes": bytes,
                         "Exception": Exception, "KeyError": KeyError},
        "_Reject": _Reject,
        "_explain": make_explain(layout),
        "_fit": _make_fit(layout),
        "_nopage": _make_nopage(layout),
        "_inf": math.inf,
        **src.ns,
    }
    exec(compile(source, filename, "exec"), namespace)  # noqa: S102 - our own generated code
    return Compiled(layout, namespace[f"decode_{ident}"], namespace[f"encode_{ident}"], source)
