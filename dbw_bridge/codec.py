"""DBC codec: a DBC file compiled, once at load, into fast per-message functions.

cantools parses the DBC (strict by default) and is not used after that. For
every message the codec builds a frozen :class:`MessageLayout`
(:mod:`dbw_bridge.codec_layout`) and generates the Python source of one decode
and one encode function (:mod:`dbw_bridge.codec_compile`), bit-identical with
``cantools`` (``decode_choices=False``). A frame then costs one dict lookup
and one call.

>>> codec = DbcCodec.from_file("dbc/dbw_reference.dbc")
>>> codec.decode(0x101, bytes.fromhex("0300000000000500"))
{'GEAR_STATE': 3, 'COUNTER': 5, 'CHECKSUM': 0}
>>> codec.encode("GEAR_RPT", {"GEAR_STATE": 3, "COUNTER": 5, "CHECKSUM": 0}).hex()
'0300000000000500'

Multiplexed messages decode to the multiplexer and the signals of the page the
payload selects, as cantools does; IEEE float signals (``SIG_VALTYPE_``) decode
to floats. Container messages are refused at load with a
:class:`~dbw_bridge.errors.DbcError`; ``messages=`` selects the others.
:meth:`DbcCodec.decode_batch` decodes many payloads at once with numpy
(:mod:`dbw_bridge.codec_batch`).
"""

from __future__ import annotations

import logging
import re
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dbw_bridge.codec_compile import RANGE_TOLERANCE, Compiled, compile_message
from dbw_bridge.codec_layout import (
    MessageLayout,
    SignalLayout,
    UnknownNameError,
    did_you_mean,
    layout_from_cantools,
)
from dbw_bridge.errors import DbcError, DecodeError, EncodeError

if TYPE_CHECKING:
    import numpy as np

    from dbw_bridge.codec_batch import BatchDecoder

__all__ = [
    "DEFAULT_ENCODING",
    "RANGE_TOLERANCE",
    "DbcCodec",
    "DbcLayouts",
    "Decoder",
    "Encoder",
    "MessageLayout",
    "SignalLayout",
    "UnknownNameError",
    "load_dbc",
    "load_layouts",
    "read_dbc_text",
]

log = logging.getLogger(__name__)

Decoder = Callable[[bytes], dict[str, float | int]]
Encoder = Callable[[Mapping[str, float | int]], bytes]

#: What ``cantools.database.load_file`` reads a DBC as: cp1252, an undefined
#: byte (0x81, 0x8D, 0x8F, 0x90, 0x9D) becoming U+FFFD.
DEFAULT_ENCODING = "cp1252"


def _frame_id_text(frame_id: int) -> str:
    return f"0x{frame_id:x} ({frame_id})"


def _line_and_column(data: bytes, offset: int) -> tuple[int, int]:
    line = data.count(b"\n", 0, offset) + 1
    return line, offset - (data.rfind(b"\n", 0, offset) + 1) + 1


# --------------------------------------------------------------------------
# Reading DBC files
# --------------------------------------------------------------------------


def read_dbc_text(path: str | Path, encoding: str | None = None) -> str:
    """The text of a DBC file, read as cantools' ``load_file`` reads it by default.

    ``encoding`` None: cp1252 with undefined bytes replaced by U+FFFD (a
    warning names the first such byte and its line). An explicit encoding is
    strict: a byte it cannot decode is a :class:`DbcError` naming the byte,
    line and column.

    :raises DbcError: unreadable file, unknown encoding or undecodable byte.
    """
    return _dbc_text(_dbc_bytes(path), str(path), encoding)


def _dbc_bytes(path: str | Path) -> bytes:
    try:
        return Path(path).read_bytes()
    except OSError as error:
        raise DbcError(f"{path}: cannot read DBC: {error.strerror or error}") from error


def _dbc_text(data: bytes, name: str, encoding: str | None) -> str:
    if encoding is None:
        text = data.decode(DEFAULT_ENCODING, errors="replace")
        if "\ufffd" in text:
            bad = [i for i, b in enumerate(data) if b in (0x81, 0x8D, 0x8F, 0x90, 0x9D)]
            if bad:
                line, column = _line_and_column(data, bad[0])
                log.warning(
                    "%s:%d:%d: byte 0x%02x is not %s; read as U+FFFD as cantools does "
                    "(%d such byte(s); pass encoding='utf-8' if the file is UTF-8)",
                    name, line, column, data[bad[0]], DEFAULT_ENCODING, len(bad),
                )
        return text
    try:
        return data.decode(encoding)
    except LookupError:
        raise DbcError(f"{name}: unknown encoding {encoding!r}") from None
    except UnicodeDecodeError as error:
        line, column = _line_and_column(data, error.start)
        raise DbcError(
            f"{name}:{line}:{column}: cannot read DBC as {encoding}: byte 0x{data[error.start]:02x} "
            f"({error.reason}); cantools' default is encoding={DEFAULT_ENCODING!r} with replacement "
            f"(leave encoding out)"
        ) from None


def load_dbc(path: str | Path, *, encoding: str | None = None) -> Any:
    """Parse a DBC file into a ``cantools.database.can.Database`` (load time only).

    For callers that want cantools' own objects; the project itself loads DBC files through
    :func:`load_layouts` (the one loader, with its cache). One strictness: cantools parses leniently
    (a message cantools' strict mode refuses does not refuse the file) and the codec checks every
    message it compiles itself (overlaps, fit, lengths: :mod:`dbw_bridge.codec_layout`), at least
    as strictly as cantools' strict mode and naming the file's line. See :func:`read_dbc_text`
    for ``encoding``.

    :raises DbcError: unreadable file, two messages with one frame id, or a parse error (with
        cantools' line and column).
    """
    text = read_dbc_text(path, encoding)
    _check_unique_frame_ids(path, text)
    return _parse(text, str(path))


def _check_unique_frame_ids(path: str | Path, text: str) -> None:
    """Two ``BO_`` lines with one frame id: name the id and both messages (cantools reports
    something else, later: an unused VAL_ or a silently overwritten message)."""
    seen: dict[int, tuple[str, int]] = {}
    for number, line in enumerate(text.splitlines(), 1):
        parts = line.split()
        if len(parts) < 3 or parts[0] != "BO_" or not parts[1].isdigit():
            continue
        frame_id, name = int(parts[1]), parts[2].rstrip(":")
        masked = frame_id & 0x1FFFFFFF
        if masked in seen:
            other, first = seen[masked]
            raise DbcError(f"{path}:{number}: frame id 0x{masked:X} ({masked}) of {name} is already "
                           f"{other}'s (line {first}): every message needs its own frame id")
        seen[masked] = (name, number)


def _parse(text: str, source: str) -> Any:
    import cantools  # load time only

    db = cantools.database.can.Database(strict=False)
    try:
        db.add_dbc_string(text)
    except Exception as error:  # cantools raises several unrelated types
        raise DbcError(f"{source}: {error}") from error
    return db


class DbcLayouts:
    """One DBC file's messages as the codec compiles them: per message, in DBC order, its frozen
    layout, or None when the codec refuses it (:meth:`layout` then raises the refusal).

    What :func:`load_layouts` returns and :meth:`DbcCodec.from_layouts` compiles; the config loads
    its DBC through it too, so the daemon, replay and decode share one loader (the daemon without
    the cache: ``use_cache=False``).
    """

    __slots__ = ("_db", "entries", "from_cache", "source", "text")

    def __init__(self, source: str, text: str, entries: Iterable[tuple[str, int, MessageLayout | None]],
                 db: Any = None, from_cache: bool = False) -> None:
        self.source = source
        self.text = text
        self.entries: tuple[tuple[str, int, MessageLayout | None], ...] = tuple(entries)
        self.from_cache = from_cache
        self._db = db

    @property
    def names(self) -> list[str]:
        """Every message name, in DBC order (refused messages included)."""
        return [name for name, _, _ in self.entries]

    @property
    def ids(self) -> dict[int, str]:
        """Frame id (without CAN_EFF_FLAG) -> message name."""
        return {frame_id: name for name, frame_id, _ in self.entries}

    def database(self) -> Any:
        """The ``cantools.database.can.Database`` of the text (parsed on first use: refusals only)."""
        if self._db is None:
            self._db = _parse(self.text, self.source)
        return self._db

    def layout(self, index: int) -> MessageLayout:
        """The layout of entry ``index``; :class:`DbcError` (naming the file's line) if refused."""
        layout = self.entries[index][2]
        if layout is None:  # the refusal again, through cantools, with this file's lines
            layout_from_cantools(self.database().messages[index], _Locator(self.source, self.text))
            raise DbcError(f"{self.source}: message {self.entries[index][0]}: refused")  # not reached
        return layout


def load_layouts(path: str | Path, *, encoding: str | None = None, use_cache: bool = True) -> DbcLayouts:
    """The one DBC loader: the layouts of every message of ``path`` (see :class:`DbcLayouts`).

    The layouts of a DBC file are cached as plain JSON, keyed by the file's bytes and the options
    (:mod:`dbw_bridge.codec_cache`): a warm load needs no cantools. See :func:`read_dbc_text` for
    ``encoding``. ``use_cache=False`` parses the DBC and neither reads nor writes the cache, as
    ``DBW_BRIDGE_NO_CACHE=1`` does: what the daemon does, since a cache entry is integrity-checked
    but not authenticated (whoever can write the cache folder could change what is encoded).

    :raises DbcError: unreadable file, two messages with one frame id, or a parse error (with
        cantools' line and column).
    """
    from dbw_bridge import codec_cache

    source = str(path)
    data = _dbc_bytes(path)
    text = _dbc_text(data, source, encoding)
    folder = codec_cache.cache_dir() if use_cache else None
    key = codec_cache.cache_key(data, encoding) if folder is not None else ""
    if folder is not None:
        cached = codec_cache.read_entry(folder, key)
        if cached is not None:
            log.debug("%s: layouts from the cache %s", source, folder)
            return DbcLayouts(source, text, cached, from_cache=True)
    _check_unique_frame_ids(path, text)
    db = _parse(text, source)
    locate = _Locator(source, text)
    entries: list[tuple[str, int, MessageLayout | None]] = []
    for message in db.messages:
        try:
            layout: MessageLayout | None = layout_from_cantools(message, locate)
        except DbcError:
            layout = None  # refused: DbcLayouts.layout says why, with this file's lines
        entries.append((message.name, message.frame_id, layout))
    if folder is not None:
        codec_cache.write_entry(folder, key, entries)
    return DbcLayouts(source, text, entries, db)


_BO = re.compile(r"^\s*BO_\s+\d+\s+(\w+)\s*:")
_SG = re.compile(r"^\s*SG_\s+(\w+)[\s:]")


class _Locator:
    """``"file:line: "`` of a message or signal in a DBC file, for error messages only.

    Reads the file (again) only when an error needs a line number.
    """

    def __init__(self, source: str, text: str | None = None) -> None:
        self.source = source
        self._text = text
        self._lines: dict[tuple[str, str | None], int] | None = None

    def _index(self) -> dict[tuple[str, str | None], int]:
        if self._lines is None:
            self._lines = {}
            text = self._text
            if text is None:
                try:
                    text = Path(self.source).read_bytes().decode("latin-1")
                except OSError:
                    text = ""
            message = None
            for number, line in enumerate(text.splitlines(), 1):
                found = _BO.match(line)
                if found:
                    message = found.group(1)
                    self._lines.setdefault((message, None), number)
                    continue
                found = _SG.match(line)
                if found and message is not None:
                    self._lines.setdefault((message, found.group(1)), number)
                elif line.strip() and not line[:1].isspace():
                    message = None
        return self._lines

    def __call__(self, message: str, signal: str | None = None) -> str:
        index = self._index()
        line = index.get((message, signal)) or index.get((message, None))
        return f"{self.source}:{line}: " if line else f"{self.source}: "


def _select(keys: list[tuple[str, int]], messages: Iterable[str | int] | None) -> list[int]:
    """Indices into ``keys`` (name, frame id) of ``messages`` (all when None), in their order."""
    if messages is None:
        return list(range(len(keys)))
    by_name = {name: i for i, (name, _) in enumerate(keys)}
    by_id = {frame_id: i for i, (_, frame_id) in enumerate(keys)}
    chosen: list[int] = []
    for key in messages:
        if isinstance(key, str):
            found = by_name.get(key)
            if found is None:
                raise DbcError(f"no message named {key!r}{did_you_mean(key, by_name)}")
        elif isinstance(key, int) and not isinstance(key, bool):
            found = by_id.get(key)
            if found is None:
                hint = did_you_mean(f"0x{key:x}", [f"0x{i:x}" for i in by_id])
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

    __slots__ = ("_batch", "_by_id", "_by_name", "_compiled", "_decoders", "_encoders", "source")

    def __init__(self, compiled: Iterable[Compiled], source: str = "<database>") -> None:
        """Use :meth:`from_file` or :meth:`from_database`."""
        self.source = source
        self._compiled: tuple[Compiled, ...] = tuple(compiled)
        self._by_id: dict[int, Compiled] = {}
        self._by_name: dict[str, Compiled] = {}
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
        self._batch: dict[int, Any] = {}

    # ---- construction --------------------------------------------------

    @classmethod
    def from_file(
        cls,
        path: str | Path,
        messages: Iterable[str | int] | None = None,
        *,
        encoding: str | None = None,
    ) -> DbcCodec:
        """Load a DBC file (:func:`load_layouts`) and compile its messages (all, or those named in ``messages``).

        Every compiled message is checked (overlapping signals, signals outside the frame, ...);
        ``messages=`` leaves a refused message out. ``encoding``: see :func:`read_dbc_text`
        (default: as cantools reads it).

        :raises DbcError: unreadable file, parse error (with cantools' line and
            column), unknown message in ``messages``, or an unsupported message
            (with the file's line).
        """
        return cls.from_layouts(load_layouts(path, encoding=encoding), messages)

    @classmethod
    def from_layouts(cls, layouts: DbcLayouts, messages: Iterable[str | int] | None = None) -> DbcCodec:
        """Compile messages of a loaded :class:`DbcLayouts` (all, or those named in ``messages``).

        :raises DbcError: unknown message in ``messages``, or an unsupported message (with the
            file's line).
        """
        return cls._compile([(name, frame_id) for name, frame_id, _ in layouts.entries], layouts.layout,
                            messages, layouts.source, _Locator(layouts.source, layouts.text))

    @classmethod
    def from_database(
        cls,
        db: Any,
        messages: Iterable[str | int] | None = None,
        *,
        source: str = "<database>",
    ) -> DbcCodec:
        """Compile the messages of a loaded ``cantools.database.can.Database``.

        When ``source`` is the DBC's path, errors name its lines.

        :raises DbcError: unknown message in ``messages`` or an unsupported message.
        """
        locate = _Locator(source)
        found = list(db.messages)
        return cls._compile([(m.name, m.frame_id) for m in found],
                            lambda i: layout_from_cantools(found[i], locate), messages, source, locate)

    @classmethod
    def _compile(cls, keys: list[tuple[str, int]], layout_of: Callable[[int], MessageLayout],
                 messages: Iterable[str | int] | None, source: str, locate: _Locator) -> DbcCodec:
        try:
            selected = _select(keys, messages)
        except DbcError as error:
            raise DbcError(f"{source}: {error}") from None
        used: set[str] = set()
        compiled = []
        for index in selected:
            try:
                layout = layout_of(index)
            except DbcError as error:
                hint = "" if messages is not None else "; pass messages= to load the others"
                raise DbcError(f"{error}{hint}") from None
            for name, why in layout.ignored_signals.items():
                log.warning("%smessage %s: signal %s is ignored (as cantools does): %s",
                            locate(layout.name, name), layout.name, name, why)
            compiled.append(compile_message(layout, _identifier(layout.name, used)))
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

    def _lookup(self, key: str | int) -> Compiled:
        found = self._by_name.get(key) if isinstance(key, str) else self._by_id.get(key)  # type: ignore[arg-type]
        if found is None:
            if isinstance(key, str):
                raise UnknownNameError(
                    f"{self.source}: no message named {key!r}{did_you_mean(key, self._by_name)}"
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

        A multiplexed message gives its multiplexer(s), the signals of every
        frame and those of the page the payload selects, exactly as cantools.

        :raises DecodeError: unknown frame id, a payload shorter than the
            message, or a multiplexer value without a page (as cantools).
        """
        try:
            return self._decoders[frame_id](data)  # generated code raises no KeyError
        except KeyError:
            raise DecodeError(f"{self.source}: unknown frame id {_frame_id_text(frame_id)}") from None

    def encode(self, name_or_frame_id: str | int, values: Mapping[str, float | int]) -> bytes:
        """The full-length payload for physical ``values`` (one per signal, no more).

        For a multiplexed message: the multiplexer value(s) and exactly the
        signals of the page they select (and those of every frame).

        :raises EncodeError: unknown message, missing or unknown signal, a
            signal not on the selected page, a multiplexer value without a
            page, a value that is not a finite number, outside [minimum,
            maximum] or outside the raw range of its bit field. Nothing is ever
            wrapped or clipped.
        """
        try:
            fn = self._encoders[name_or_frame_id]
        except (KeyError, TypeError):
            if isinstance(name_or_frame_id, str):
                hint = did_you_mean(name_or_frame_id, self._by_name)
                raise EncodeError(f"{self.source}: no message named {name_or_frame_id!r}{hint}") from None
            raise EncodeError(
                f"{self.source}: no message with frame id {_frame_id_text(name_or_frame_id)}"
            ) from None
        return fn(values)

    # ---- offline -------------------------------------------------------

    def decode_batch(self, frame_id: int, payloads: np.ndarray, *,
                     unknown_page: str = "raise") -> dict[str, np.ndarray]:
        """Decode many payloads of one message at once (numpy; see :mod:`dbw_bridge.codec_batch`).

        ``payloads``: 2-D ``uint8`` array, one row a frame of the message's
        length (wider rows: the extra bytes are ignored). Returns one array per
        signal, row ``i`` equal to ``decode(frame_id, payloads[i])``; a signal
        not on a row's page is masked (``numpy.ma``).

        :raises DecodeError: unknown frame id, rows shorter than the message,
            or (``unknown_page="raise"``) a row whose multiplexer value selects
            no page.
        """
        return self.batch_decoder(frame_id)(payloads, unknown_page=unknown_page)

    def batch_decoder(self, frame_id: int) -> BatchDecoder:
        """The message's :class:`~dbw_bridge.codec_batch.BatchDecoder` (built on first use).

        :raises DecodeError: unknown frame id.
        """
        batch = self._batch.get(frame_id)
        if batch is None:
            from dbw_bridge.codec_batch import BatchDecoder

            try:
                layout = self._by_id[frame_id].layout
            except KeyError:
                raise DecodeError(f"{self.source}: unknown frame id {_frame_id_text(frame_id)}") from None
            batch = self._batch[frame_id] = BatchDecoder(layout)
        return batch
