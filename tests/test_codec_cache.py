"""The DBC layouts cache (dbw_bridge.codec_cache): a codec loaded from it is the codec loaded without it.

"The same codec": the same generated source for every message (decode and encode are generated from
the layout alone), equal layouts and page trees, and, checked on payloads, bit-identical decode,
encode and batch decode. A cache file that is truncated, corrupt, of another format or key, or that
holds a layout no DBC could give is ignored and rebuilt; a folder that cannot be written is no error.
"""

from __future__ import annotations

import json
import logging
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from dbc_strategies import dbc_messages
from hypothesis import HealthCheck, given, settings
from oracles import same_value

from dbw_bridge import codec_cache
from dbw_bridge.codec import DbcCodec, load_layouts
from dbw_bridge.errors import DbcError, DecodeError, EncodeError
from paths import REFERENCE_CONFIG, REFERENCE_DBC, REPO

DATA = Path(__file__).parent / "data"
PROJECT_DBCS = [REFERENCE_DBC, DATA / "features.dbc", DATA / "awkward.dbc",
                DATA / "toyota_rav4_comma2k19" / "toyota_2017.dbc"]


def _fresh(path: Path, monkeypatch: pytest.MonkeyPatch, **kwargs) -> DbcCodec:
    with monkeypatch.context() as m:
        m.setenv("DBW_BRIDGE_NO_CACHE", "1")
        layouts = load_layouts(path, **kwargs)
        assert not layouts.from_cache
        return DbcCodec.from_layouts(layouts, _compilable(layouts))


def _compilable(layouts) -> list[str]:
    return [name for name, _, layout in layouts.entries if layout is not None]


def _cached(path: Path, **kwargs) -> DbcCodec:
    load_layouts(path, **kwargs)  # writes the entry (or finds it)
    layouts = load_layouts(path, **kwargs)
    assert layouts.from_cache, "the second load must come from the cache"
    return DbcCodec.from_layouts(layouts, _compilable(layouts))


def _same_codec(fresh: DbcCodec, cached: DbcCodec, seed: int = 0) -> None:
    assert [m.name for m in cached.messages] == [m.name for m in fresh.messages]
    rng = random.Random(seed)
    for layout in fresh.messages:
        other = cached.message(layout.name)
        assert other == layout and other.tree == layout.tree and dict(other.ignored_signals) == dict(
            layout.ignored_signals)
        assert cached.generated_source(layout.name) == fresh.generated_source(layout.name)
        payloads = [bytes(rng.getrandbits(8) for _ in range(layout.length)) for _ in range(64)]
        payloads += [bytes(layout.length), b"\xff" * layout.length]
        for data in payloads:
            want = _same_outcome(lambda codec: codec.decode(layout.frame_id, data), fresh, cached, DecodeError)
            if want is not None:
                _same_outcome(lambda codec: codec.encode(layout.name, want), fresh, cached, EncodeError)
        rows = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(len(payloads), layout.length) \
            if layout.length else np.zeros((len(payloads), 0), dtype=np.uint8)
        want_batch = fresh.decode_batch(layout.frame_id, rows, unknown_page="mask")
        got_batch = cached.decode_batch(layout.frame_id, rows, unknown_page="mask")
        assert list(got_batch) == list(want_batch)
        for name, column in want_batch.items():
            assert got_batch[name].dtype == column.dtype
            here = ~np.ma.getmaskarray(column)
            assert np.array_equal(~np.ma.getmaskarray(got_batch[name]), here)
            got_values, want_values = np.ma.getdata(got_batch[name])[here], np.ma.getdata(column)[here]
            assert all(map(same_value, got_values.tolist(), want_values.tolist()))


def _same_outcome(call, fresh: DbcCodec, cached: DbcCodec, error_type: type[Exception]):
    """``call(codec)`` on both: the same result (bit for bit, types, key order) or the same error; the result."""
    try:
        want = call(fresh)
    except error_type as error:
        with pytest.raises(error_type) as got_error:
            call(cached)
        assert str(got_error.value) == str(error)
        return None
    got = call(cached)
    if isinstance(want, dict):
        assert list(got) == list(want) and all(same_value(got[k], want[k]) for k in want)
    else:
        assert got == want
    return want


@pytest.mark.parametrize("path", PROJECT_DBCS, ids=lambda p: p.name)
def test_a_cached_codec_is_the_fresh_codec_on_every_project_dbc(path: Path, cache: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    _same_codec(_fresh(path, monkeypatch), _cached(path))
    assert len(list(cache.glob("*.json"))) == 1


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                 HealthCheck.function_scoped_fixture])
@given(case=dbc_messages())
def test_a_cached_codec_is_the_fresh_codec_on_random_dbcs(case, tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "random.dbc"
    path.write_text(case.text)
    monkeypatch.setenv("DBW_BRIDGE_CACHE_DIR", str(tmp_path / "cache"))
    _same_codec(_fresh(path, monkeypatch), _cached(path))


def test_a_warm_load_imports_neither_cantools_nor_python_can(cache: Path) -> None:
    load_layouts(REFERENCE_DBC)  # the cold load fills the cache
    code = ("import sys; from dbw_bridge.config import load_config; load_config(sys.argv[1]); "
            "print(sorted(m for m in ('cantools', 'can') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code, str(REFERENCE_CONFIG)], check=True, capture_output=True,
                         text=True, env={**os.environ, "DBW_BRIDGE_CACHE_DIR": str(cache)}, cwd=REPO)
    assert out.stdout.strip() == "[]"


def test_the_key_is_the_bytes_and_the_options(cache: Path, tmp_path: Path) -> None:
    data = REFERENCE_DBC.read_bytes()
    assert codec_cache.cache_key(data, None) == codec_cache.cache_key(data, None)
    assert codec_cache.cache_key(data, None) != codec_cache.cache_key(data, "utf-8")
    assert codec_cache.cache_key(data, None) != codec_cache.cache_key(data + b"\n", None)
    copy = tmp_path / "elsewhere.dbc"  # the same bytes under another name: the same entry
    shutil.copy(REFERENCE_DBC, copy)
    load_layouts(REFERENCE_DBC)
    assert load_layouts(copy).from_cache
    assert load_layouts(copy).source == str(copy)


def test_an_edited_dbc_is_a_new_entry(cache: Path, tmp_path: Path) -> None:
    path = tmp_path / "car.dbc"
    text = REFERENCE_DBC.read_text()
    path.write_text(text)
    before = DbcCodec.from_file(path)
    path.write_text(text.replace("0|16@1+ (0.01,0) [0|655.35]", "0|16@1+ (0.02,0) [0|1310.7]", 1))
    after = DbcCodec.from_file(path)
    assert before.message("VEHICLE_SPEED_RPT").signal("VEH_SPEED").scale == 0.01
    assert after.message("VEHICLE_SPEED_RPT").signal("VEH_SPEED").scale == 0.02
    assert len(list(cache.glob("*.json"))) == 2


def _entry(cache: Path) -> Path:
    (entry,) = cache.glob("*.json")
    return entry


def _rewrite_body(entry: Path, change) -> None:
    """Change the JSON body and give it a valid checksum (a file that is sound but not ours)."""
    head, _, body = entry.read_bytes().partition(b"\n")
    document = json.loads(body)
    change(document)
    body = json.dumps(document).encode()
    import hashlib

    entry.write_bytes(b"dbw-bridge codec layouts " + hashlib.sha256(body).hexdigest().encode() + b"\n" + body)


def _set_signal_length(doc, value) -> None:
    doc["messages"][0]["layout"]["signals"][0]["length"] = value


CORRUPTIONS = {
    "truncated": lambda e: e.write_bytes(e.read_bytes()[: len(e.read_bytes()) // 2]),
    "empty": lambda e: e.write_bytes(b""),
    "one byte flipped": lambda e: e.write_bytes(e.read_bytes()[:-20] + bytes([e.read_bytes()[-20] ^ 1])
                                                + e.read_bytes()[-19:]),
    "no header": lambda e: e.write_bytes(e.read_bytes().partition(b"\n")[2]),
    "binary garbage": lambda e: e.write_bytes(os.urandom(4096)),
    "another format": lambda e: _rewrite_body(e, lambda d: d.update(format=d["format"] + 1)),
    "another key": lambda e: _rewrite_body(e, lambda d: d.update(key="0" * 64)),
    "a string for a number": lambda e: _rewrite_body(e, lambda d: _set_signal_length(d, "16")),
    "a bool for a number": lambda e: _rewrite_body(e, lambda d: _set_signal_length(d, True)),
    "a layout no DBC gives": lambda e: _rewrite_body(e, lambda d: _set_signal_length(d, 65)),
    "code in a name": lambda e: _rewrite_body(
        e, lambda d: d["messages"][0]["layout"]["signals"][0].update(scale="__import__('os').system('false')")),
    "a page of an unknown signal": lambda e: _rewrite_body(
        e, lambda d: d["messages"][0]["layout"]["tree"]["signals"].append("NOT_THERE")),
    "a list for the document": lambda e: _rewrite_body(e, lambda d: d.clear()),
    "a tree the signals do not give": lambda e: _rewrite_body(
        e, lambda d: d["messages"][0]["layout"]["tree"]["signals"].pop()),
    "a page of a signal that is no multiplexer": lambda e: _rewrite_body(
        e, lambda d: d["messages"][0]["layout"]["tree"]["pages"].append(["VEH_SPEED", [[1, {"signals": [],
                                                                                             "pages": []}]]])),
}


@pytest.mark.parametrize("corrupt", CORRUPTIONS.values(), ids=CORRUPTIONS.keys())
def test_a_bad_cache_file_is_ignored_and_rebuilt(corrupt, cache: Path, monkeypatch: pytest.MonkeyPatch,
                                                 caplog: pytest.LogCaptureFixture) -> None:
    fresh = _fresh(REFERENCE_DBC, monkeypatch)
    load_layouts(REFERENCE_DBC)
    entry = _entry(cache)
    good = entry.read_bytes()
    corrupt(entry)
    assert entry.read_bytes() != good
    with caplog.at_level(logging.DEBUG, logger="dbw_bridge.codec_cache"):
        layouts = load_layouts(REFERENCE_DBC)
    assert not layouts.from_cache
    assert any("ignored" in r.message and "rebuilding" in r.message for r in caplog.records)
    assert entry.read_bytes() == good  # rebuilt
    _same_codec(fresh, DbcCodec.from_layouts(layouts))
    assert load_layouts(REFERENCE_DBC).from_cache


def test_a_cache_folder_that_cannot_be_written_is_no_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DBW_BRIDGE_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.delenv("DBW_BRIDGE_NO_CACHE", raising=False)
    _same_codec(_fresh(REFERENCE_DBC, monkeypatch), DbcCodec.from_file(REFERENCE_DBC))
    assert not load_layouts(REFERENCE_DBC).from_cache


@pytest.mark.skipif(hasattr(os, "geteuid") and os.geteuid() == 0, reason="root writes into a read-only folder")
def test_a_read_only_cache_folder_is_no_error(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    cache.mkdir()
    cache.chmod(0o500)
    try:
        assert not load_layouts(REFERENCE_DBC).from_cache
        assert list(cache.iterdir()) == []
    finally:
        cache.chmod(0o700)


def test_a_read_only_cache_file_is_still_read(cache: Path) -> None:
    load_layouts(REFERENCE_DBC)
    _entry(cache).chmod(0o400)
    assert load_layouts(REFERENCE_DBC).from_cache


def test_no_cache_reads_and_writes_nothing(cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    load_layouts(REFERENCE_DBC)
    monkeypatch.setenv("DBW_BRIDGE_NO_CACHE", "1")
    assert codec_cache.cache_dir() is None
    assert not load_layouts(REFERENCE_DBC).from_cache
    shutil.rmtree(cache)
    DbcCodec.from_file(DATA / "features.dbc")
    assert not cache.exists()


def test_the_default_folder_is_the_users_cache(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.delenv("DBW_BRIDGE_CACHE_DIR")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert codec_cache.cache_dir() == tmp_path / "xdg" / "dbw-bridge"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert codec_cache.cache_dir() == tmp_path / "home" / ".cache" / "dbw-bridge"


def test_old_entries_are_pruned(cache: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(codec_cache, "MAX_ENTRIES", 3)
    text = REFERENCE_DBC.read_text()
    for n in range(5):
        path = tmp_path / f"car{n}.dbc"
        path.write_text(text + "\n" * (n + 1))
        load_layouts(path)
    assert len(list(cache.glob("*.json"))) == 3


def _refusing_dbc(path: Path) -> Path:
    """The reference DBC plus a message whose signals overlap (the codec refuses it)."""
    path.write_text(REFERENCE_DBC.read_text() + (
        '\nBO_ 1536 OVERLAPPING: 8 ECU\n SG_ A : 0|8@1+ (1,0) [0|255] "" GW\n SG_ B : 4|8@1+ (1,0) [0|255] "" GW\n'))
    return path


def test_a_refused_message_gives_the_same_error_from_the_cache(cache: Path, tmp_path: Path,
                                                               monkeypatch: pytest.MonkeyPatch) -> None:
    first = _refusing_dbc(tmp_path / "first.dbc")
    with monkeypatch.context() as m:
        m.setenv("DBW_BRIDGE_NO_CACHE", "1")
        with pytest.raises(DbcError) as fresh:
            DbcCodec.from_file(first)
    with pytest.raises(DbcError) as cold:
        DbcCodec.from_file(first)
    second = _refusing_dbc(tmp_path / "second.dbc")  # the same bytes: the cached entry, another name
    assert load_layouts(second).from_cache
    with pytest.raises(DbcError) as warm:
        DbcCodec.from_file(second)
    assert str(cold.value) == str(fresh.value)
    assert "first.dbc:" in str(fresh.value) and "overlap" in str(fresh.value)
    assert str(warm.value) == str(fresh.value).replace("first.dbc", "second.dbc")
    codec = DbcCodec.from_file(second, ["VEHICLE_SPEED_RPT"])  # the others still load
    assert "VEHICLE_SPEED_RPT" in codec


def test_ignored_signals_are_reported_from_the_cache(cache: Path, caplog: pytest.LogCaptureFixture) -> None:
    path = DATA / "features.dbc"
    load_layouts(path)
    with caplog.at_level(logging.WARNING):
        layouts = load_layouts(path)
        DbcCodec.from_layouts(layouts, ["ORPHANS"])
    assert layouts.from_cache
    assert any("features.dbc:66: message ORPHANS: signal ORPHAN_2 is ignored" in r.message for r in caplog.records)


def test_a_replaced_byte_is_reported_from_the_cache(cache: Path, tmp_path: Path,
                                                    caplog: pytest.LogCaptureFixture) -> None:
    path = tmp_path / "quote.dbc"
    path.write_bytes(REFERENCE_DBC.read_bytes().replace(b'VERSION "dbw_reference', b'VERSION "\x9ddbw_reference', 1))
    load_layouts(path)
    with caplog.at_level(logging.WARNING):
        assert load_layouts(path).from_cache
    assert any("byte 0x9d is not cp1252" in r.message for r in caplog.records)
