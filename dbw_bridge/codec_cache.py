"""The compiled layouts of DBC files, kept as plain JSON in the user's cache folder.

Loading a DBC through cantools costs about 0.3 s of start-up (importing cantools imports
python-can), most of a short ``replay --decode-only``. The layouts the codec builds from cantools'
objects (:mod:`dbw_bridge.codec_layout`) are plain data, so :func:`dbw_bridge.codec.load_layouts`
keeps them here after the first load and builds the codec from them afterwards, without cantools.

* Plain data only: JSON, read back through a strict type check of every field. A cache file cannot
  execute code (the generated decode and encode are written again from the checked layouts, which
  put names into the code as ``repr`` literals and numbers as checked ``int``/``float``).
* One file per key: the sha256 of the DBC file's bytes, the load options (``encoding``), the
  layout format (:data:`FORMAT`), the dbw_bridge version and the files that build layouts (this
  package's and cantools', by size and modification time). Any change is a new key.
* The first line of a file holds the sha256 of the rest: a truncated, corrupt, foreign or stale
  file is ignored and rebuilt (logged at debug level), never an error and never a wrong codec.
* Written atomically (a temporary file renamed over the entry); a folder that cannot be written is
  no error (the cache is then only not kept); at most :data:`MAX_ENTRIES` files, the oldest removed.
* Where: ``$DBW_BRIDGE_CACHE_DIR``, else ``$XDG_CACHE_HOME/dbw-bridge``, else
  ``~/.cache/dbw-bridge``. ``DBW_BRIDGE_NO_CACHE=1`` turns it off (no file read or written).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

from dbw_bridge import __version__
from dbw_bridge.codec_layout import MessageLayout, PageNode, SignalLayout, _page_tree, check_layout
from dbw_bridge.fileio import NEW_FILE_FLAGS, temporary_names

__all__ = ["FORMAT", "MAX_ENTRIES", "CacheEntry", "cache_dir", "cache_key", "read_entry", "write_entry"]

log = logging.getLogger(__name__)

#: The layout format written here; a change to what a layout holds must change it.
FORMAT = 1
#: Files kept in the cache folder; writing one more removes the oldest.
MAX_ENTRIES = 64

_MAGIC = b"dbw-bridge codec layouts"

#: One message of a DBC: (name, frame id, its layout, or None when the codec refuses it).
CacheEntry = tuple[str, int, "MessageLayout | None"]


def cache_dir() -> Path | None:
    """The cache folder, or None when ``DBW_BRIDGE_NO_CACHE`` is set (to anything but ``""``/``0``)."""
    if os.environ.get("DBW_BRIDGE_NO_CACHE", "") not in ("", "0"):
        return None
    given = os.environ.get("DBW_BRIDGE_CACHE_DIR")
    if given:
        return Path(given)
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg and os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "dbw-bridge"


def _file_stamp(path: str) -> str:
    try:
        stat = os.stat(path)
    except OSError:
        return f"{path}:missing"
    return f"{path}:{stat.st_size}:{stat.st_mtime_ns}"


def _builders() -> str:
    """What builds layouts: this package's loader files and cantools' DBC parser (no import of it)."""
    here = os.path.dirname(os.path.abspath(__file__))
    stamps = [_file_stamp(os.path.join(here, name)) for name in ("codec.py", "codec_layout.py", "codec_cache.py")]
    import importlib.util

    spec = importlib.util.find_spec("cantools")
    if spec is not None and spec.origin:
        root = os.path.dirname(spec.origin)
        stamps += [_file_stamp(os.path.join(root, *parts)) for parts in (
            ("__init__.py",), ("database", "can", "formats", "dbc.py"), ("database", "can", "signal.py"),
            ("database", "can", "message.py"))]
    return "\n".join(stamps)


def cache_key(data: bytes, encoding: str | None) -> str:
    """The entry's name: sha256 of the DBC bytes, the options, the format, version and builders."""
    digest = hashlib.sha256()
    for part in (_MAGIC, str(FORMAT).encode(), __version__.encode(), repr(encoding).encode(),
                 _builders().encode("utf-8", "surrogateescape")):
        digest.update(len(part).to_bytes(8, "little") + part)
    digest.update(hashlib.sha256(data).digest())
    return digest.hexdigest()


# ---------------------------------------------------------------- layouts <-> plain data


def _signal_data(s: SignalLayout) -> dict[str, Any]:
    return {
        "name": s.name, "start": s.start, "length": s.length, "byte_order": s.byte_order,
        "is_signed": s.is_signed, "scale": s.scale, "offset": s.offset, "minimum": s.minimum,
        "maximum": s.maximum, "unit": s.unit,
        "choices": None if s.choices is None else [[k, v] for k, v in s.choices.items()],
        "is_float": s.is_float, "is_multiplexer": s.is_multiplexer, "multiplexer": s.multiplexer,
        "multiplexer_ids": None if s.multiplexer_ids is None else list(s.multiplexer_ids),
    }


def _node_data(node: PageNode) -> dict[str, Any]:
    return {"signals": [s.name for s in node.signals],
            "pages": [[mux, [[value, _node_data(page)] for value, page in pages.items()]]
                      for mux, pages in node.pages.items()]}


def layout_data(layout: MessageLayout) -> dict[str, Any]:
    """A layout as JSON-ready plain data (the tree by signal names)."""
    return {
        "name": layout.name, "frame_id": layout.frame_id, "is_extended_frame": layout.is_extended_frame,
        "is_fd": layout.is_fd, "length": layout.length, "cycle_time": layout.cycle_time,
        "senders": list(layout.senders), "receivers": list(layout.receivers),
        "signals": [_signal_data(s) for s in layout.signals],
        "tree": None if layout.tree is None else _node_data(layout.tree),
        "ignored_signals": [[name, why] for name, why in layout.ignored_signals.items()],
    }


class _Bad(Exception):
    """Internal: a cache file's content is not a layout of this format."""


def _is_int(value: Any) -> bool:
    return type(value) is int


def _is_number(value: Any) -> bool:
    return type(value) in (int, float)


def _is_str(value: Any) -> bool:
    return type(value) is str


def _is_bool(value: Any) -> bool:
    return type(value) is bool


def _get(data: Any, key: str, check: Callable[[Any], bool], optional: bool = False) -> Any:
    if type(data) is not dict or key not in data:
        raise _Bad(f"no {key}")
    value = data[key]
    if (value is None and optional) or check(value):
        return value
    raise _Bad(f"{key}: {value!r}")


def _list(data: Any, key: str, optional: bool = False) -> list[Any] | None:
    return _get(data, key, lambda v: type(v) is list, optional)


def _pairs(items: list[Any], check_key: Callable[[Any], bool], check_value: Callable[[Any], bool]) -> list[Any]:
    for item in items:
        if type(item) is not list or len(item) != 2 or not check_key(item[0]) or not check_value(item[1]):
            raise _Bad(f"pair {item!r}")
    return items


def _signal(data: Any) -> SignalLayout:
    choices = _list(data, "choices", optional=True)
    ids = _list(data, "multiplexer_ids", optional=True)
    if ids is not None and not all(map(_is_int, ids)):
        raise _Bad("multiplexer_ids")
    byte_order = _get(data, "byte_order", lambda v: v in ("little_endian", "big_endian"))
    return SignalLayout(
        name=_get(data, "name", _is_str), start=_get(data, "start", _is_int),
        length=_get(data, "length", _is_int), byte_order=byte_order,
        is_signed=_get(data, "is_signed", _is_bool), scale=_get(data, "scale", _is_number),
        offset=_get(data, "offset", _is_number), minimum=_get(data, "minimum", _is_number, True),
        maximum=_get(data, "maximum", _is_number, True), unit=_get(data, "unit", _is_str),
        choices=None if choices is None else MappingProxyType(dict(_pairs(choices, _is_int, _is_str))),
        is_float=_get(data, "is_float", _is_bool), is_multiplexer=_get(data, "is_multiplexer", _is_bool),
        multiplexer=_get(data, "multiplexer", _is_str, True),
        multiplexer_ids=None if ids is None else tuple(ids),
    )


def _node(data: Any, by_name: Mapping[str, SignalLayout], depth: int = 0) -> PageNode:
    if depth > 64:
        raise _Bad("page tree too deep")
    names = _list(data, "signals")
    try:
        signals = tuple(by_name[name] for name in names)  # type: ignore[union-attr]
    except (KeyError, TypeError):
        raise _Bad("page signal") from None
    pages: dict[str, Mapping[int, PageNode]] = {}
    for mux, values in _pairs(_list(data, "pages"), _is_str, lambda v: type(v) is list):  # type: ignore[arg-type]
        pages[mux] = MappingProxyType({value: _node(node, by_name, depth + 1)
                                       for value, node in _pairs(values, _is_int, lambda v: type(v) is dict)})
    return PageNode(signals, MappingProxyType(pages))


def layout_from_data(data: Any) -> MessageLayout:
    """The layout of :func:`layout_data`, every field type-checked and the layout checked again.

    :raises ValueError: not a layout of this format.
    """
    try:
        signals = tuple(_signal(s) for s in _list(data, "signals"))  # type: ignore[union-attr]
        by_name = {s.name: s for s in signals}
        if len(by_name) != len(signals):
            raise _Bad("two signals share a name")
        tree_data = _get(data, "tree", lambda v: type(v) is dict, optional=True)
        senders, receivers = _list(data, "senders"), _list(data, "receivers")
        if not all(map(_is_str, senders + receivers)):  # type: ignore[operator]
            raise _Bad("senders, receivers")
        cycle = _get(data, "cycle_time", _is_number, optional=True)
        layout = MessageLayout(
            name=_get(data, "name", _is_str), frame_id=_get(data, "frame_id", _is_int),
            is_extended_frame=_get(data, "is_extended_frame", _is_bool), is_fd=_get(data, "is_fd", _is_bool),
            length=_get(data, "length", _is_int), cycle_time=cycle,
            senders=tuple(senders), receivers=tuple(receivers),  # type: ignore[arg-type]
            signals=signals, _by_name=MappingProxyType(by_name),
            tree=None if tree_data is None else _node(tree_data, by_name),
            ignored_signals=MappingProxyType(dict(_pairs(_list(data, "ignored_signals"), _is_str, _is_str))),  # type: ignore[arg-type]
        )
        # the page tree is the one the signals give (as codec_layout builds it): a file whose tree and
        # signals disagree is not one we wrote
        mux_choices = {s.name: list(s.choices or ()) for s in signals if s.is_multiplexer}
        if layout.tree is None or layout.tree != _page_tree(list(signals), mux_choices):
            raise _Bad("the page tree is not the signals'")
        if any(s.multiplexer is not None and s.multiplexer not in by_name for s in signals):
            raise _Bad("a multiplexer that is not a signal")
        check_layout(layout)
    except Exception as error:  # _Bad, or a check of the layout itself: not a layout we wrote
        raise ValueError(f"not a cached layout: {error}") from None
    return layout


# ---------------------------------------------------------------- files


def read_entry(folder: Path, key: str) -> list[CacheEntry] | None:
    """The messages cached under ``key``, or None (no such entry, or one that is not sound)."""
    path = folder / f"{key}.json"
    try:
        raw = path.read_bytes()
    except OSError:
        return None
    try:
        head, _, body = raw.partition(b"\n")
        if head != _MAGIC + b" " + hashlib.sha256(body).hexdigest().encode():
            raise ValueError("checksum or header")
        document = json.loads(body)
        if _get(document, "format", _is_int) != FORMAT or _get(document, "key", _is_str) != key:
            raise ValueError("another format or key")
        entries: list[CacheEntry] = []
        for item in _list(document, "messages"):  # type: ignore[union-attr]
            name, frame_id = _get(item, "name", _is_str), _get(item, "frame_id", _is_int)
            data = _get(item, "layout", lambda v: type(v) is dict, optional=True)
            layout = None if data is None else layout_from_data(data)
            if layout is not None and (layout.name, layout.frame_id) != (name, frame_id):
                raise ValueError("name or frame id")
            entries.append((name, frame_id, layout))
    except (ValueError, _Bad, RecursionError) as error:
        log.debug("%s: ignored (%s); rebuilding it", path, error)
        return None
    return entries


def write_entry(folder: Path, key: str, entries: list[CacheEntry]) -> None:
    """Keep ``entries`` under ``key`` (atomically); a folder that cannot be written is only logged."""
    document = {"format": FORMAT, "key": key, "dbw_bridge": __version__,
                "messages": [{"name": name, "frame_id": frame_id,
                              "layout": None if layout is None else layout_data(layout)}
                             for name, frame_id, layout in entries]}
    tmp = None
    try:
        body = json.dumps(document, separators=(",", ":"), allow_nan=False).encode("utf-8")  # NaN: not kept
        folder.mkdir(parents=True, exist_ok=True)
        for tmp in temporary_names(folder, f".{key[:16]}."):
            with contextlib.suppress(FileExistsError):
                fd = os.open(tmp, NEW_FILE_FLAGS, 0o600)
                break
        with os.fdopen(fd, "wb") as handle:
            handle.write(_MAGIC + b" " + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)
        os.replace(tmp, folder / f"{key}.json")
        tmp = None
        _prune(folder)
    except (OSError, ValueError) as error:  # read-only or full: the cache is only not kept
        log.debug("%s: cannot keep the DBC layouts cache: %s", folder, error)
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def _prune(folder: Path) -> None:
    files = []
    for entry in os.scandir(folder):
        if entry.name.endswith(".json") and entry.is_file():
            try:
                files.append((entry.stat().st_mtime_ns, entry.path))
            except OSError:
                continue
    for _, path in sorted(files)[:-MAX_ENTRIES]:
        try:
            os.unlink(path)
        except OSError:
            pass
