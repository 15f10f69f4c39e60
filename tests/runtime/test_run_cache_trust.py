"""``dbw-bridge run`` never takes its DBC layouts from the layouts cache (docs/safety.md, docs/codec.md).

A cache entry is integrity-checked (a sha256 header) but not authenticated: whoever can write the cache
folder can write an entry with a matching header. The test writes such an entry for the reference DBC
(THROTTLE_CMD's throttle with half its scale: every command would be sent at twice its value), shows
that the offline tools' fast path does take it, then starts the daemon's loading path (``main(["run",
...])`` up to the daemon loop) and checks that the daemon's codec is the DBC's and the entry untouched.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from paths import REFERENCE_CONFIG, REFERENCE_DBC

import dbw_bridge.cli.run as run_cli
from dbw_bridge import codec_cache
from dbw_bridge.cli import main
from dbw_bridge.codec import DbcCodec, load_layouts
from dbw_bridge.config import load_config

MESSAGE, SIGNAL = "THROTTLE_CMD", "THROTTLE_PEDAL_CMD"


def _tamper(folder: Path) -> tuple[Path, bytes]:
    """Halve the cached scale of the throttle command, with a header that matches the new body."""
    assert not load_layouts(REFERENCE_DBC).from_cache  # writes the entry
    (entry,) = folder.glob("*.json")
    head, _, body = entry.read_bytes().partition(b"\n")
    document = json.loads(body)
    (message,) = [m for m in document["messages"] if m["name"] == MESSAGE]
    (signal,) = [s for s in message["layout"]["signals"] if s["name"] == SIGNAL]
    signal["scale"] /= 2
    body = json.dumps(document, separators=(",", ":")).encode()
    magic = head.rsplit(b" ", 1)[0]
    tampered = magic + b" " + hashlib.sha256(body).hexdigest().encode() + b"\n" + body
    entry.write_bytes(tampered)
    return entry, tampered


def _scale(codec: DbcCodec) -> float:
    return codec.message(MESSAGE).signal(SIGNAL).scale


@pytest.fixture
def fresh() -> DbcCodec:
    return DbcCodec.from_layouts(load_layouts(REFERENCE_DBC, use_cache=False), [MESSAGE])


def test_a_tampered_cache_entry_is_what_the_offline_fast_path_takes(cache: Path, fresh: DbcCodec) -> None:
    """The premise of the test below: the tampered entry is sound to the cache, so it is an attack."""
    _tamper(cache)
    layouts = load_layouts(REFERENCE_DBC)
    assert layouts.from_cache
    assert _scale(DbcCodec.from_layouts(layouts, [MESSAGE])) == _scale(fresh) / 2
    assert _scale(load_config(REFERENCE_CONFIG).codec) == _scale(fresh) / 2


def test_the_daemon_takes_the_dbc_layouts_whatever_the_cache_holds(
    cache: Path, fresh: DbcCodec, restore_signals, channel: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    entry, tampered = _tamper(cache)
    started = []

    class NoLoop:
        """The daemon, stopped where its loop would start: records the bridge it was given."""

        def __init__(self, factory, bridge, **kwargs) -> None:
            started.append(bridge)

        def __enter__(self) -> NoLoop:
            return self

        def __exit__(self, *exc) -> None:
            return None

        def run(self, stop) -> None:
            return None

    monkeypatch.setattr(run_cli, "Daemon", NoLoop)
    args = ["run", "--config", str(REFERENCE_CONFIG), "--interface", "virtual", "--channel", channel,
            "--status", "never", "--no-record"]
    assert main(args) == 0
    (bridge,) = started
    codec = bridge.config.codec
    assert _scale(codec) == _scale(fresh)
    command = {s.name: 0 for s in fresh.message(MESSAGE).signals} | {SIGNAL: 40.0}
    assert codec.encode(MESSAGE, command) == fresh.encode(MESSAGE, command)
    for layout in codec.messages:  # every message the daemon uses: the DBC's generated code
        assert codec.generated_source(layout.name) == DbcCodec.from_layouts(
            load_layouts(REFERENCE_DBC, use_cache=False), [layout.name]).generated_source(layout.name)
    assert entry.read_bytes() == tampered, "the daemon neither reads nor rewrites the cache"
    assert sorted(p.name for p in cache.iterdir()) == [entry.name]


def test_use_cache_false_reads_and_writes_nothing(cache: Path) -> None:
    layouts = load_layouts(REFERENCE_DBC, use_cache=False)
    assert not layouts.from_cache and not cache.exists()
    assert codec_cache.cache_dir() == cache  # the cache is on: only the parameter keeps it out
