"""The codec against cantools on random DBCs: multiplexed pages, IEEE floats, both byte orders.

Each example writes a DBC (tests/dbc_strategies.py), loads it in cantools
(strict) and in the codec, then compares on random payloads: the decoded dict
(keys, their order, values bit for bit, types) or that both refuse a
multiplexer value without a page; and the encoded bytes of what cantools
decoded. tests/test_codec_batch.py runs the batch decoder on the same DBCs.
"""

from __future__ import annotations

import math
from typing import Any

import cantools
import pytest
from dbc_strategies import FRAME_ID, DbcCase, dbc_messages, set_field
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from oracles import same_value

from dbw_bridge.codec import DbcCodec
from dbw_bridge.errors import DecodeError, EncodeError

PROPERTY = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _load(case: DbcCase) -> tuple[DbcCodec, Any]:
    db = cantools.database.load_string(case.text, database_format="dbc", strict=True)
    return DbcCodec.from_database(db, source="<generated>"), db.get_message_by_frame_id(FRAME_ID)


@st.composite
def _payloads(draw: st.DrawFn, msg: Any, count: int = 12) -> list[bytes]:
    """Random payloads, most with every multiplexer set to one of its pages."""
    pages: dict[str, list[int]] = {}
    for s in msg.signals:
        if s.multiplexer_ids:
            pages.setdefault(s.multiplexer_signal, []).extend(s.multiplexer_ids)
        if s.is_multiplexer and s.choices:
            pages.setdefault(s.name, []).extend(s.choices)
    out = []
    for _ in range(count):
        payload = bytearray(draw(st.binary(min_size=msg.length, max_size=msg.length)))
        if pages and draw(st.integers(0, 4)):
            for name, values in pages.items():
                s = msg.get_signal_by_name(name)
                set_field(payload, s.start, s.length, s.byte_order == "big_endian", draw(st.sampled_from(values)))
        out.append(bytes(payload))
    return out


def _cantools_decode(msg: Any, payload: bytes) -> dict | None:
    try:
        return msg.decode(payload, decode_choices=False)
    except cantools.database.errors.DecodeError:
        return None


def _out_of_range(msg: Any, values: dict) -> bool:
    for name, value in values.items():
        s = msg.get_signal_by_name(name)
        tol = abs(s.scale) * 1e-6
        if (s.minimum is not None and value < s.minimum - tol) or (s.maximum is not None and value > s.maximum + tol):
            return True
    return False


@PROPERTY
@given(case=dbc_messages(), data=st.data())
def test_decode_and_encode_equal_cantools(case: DbcCase, data: st.DataObject) -> None:
    codec, msg = _load(case)
    assert codec.message(FRAME_ID).is_multiplexed == msg.is_multiplexed()
    for payload in data.draw(_payloads(msg)):
        theirs = _cantools_decode(msg, payload)
        if theirs is None:
            with pytest.raises(DecodeError, match=r"message MSG .*multiplexer \w+ value -?\d+ selects no page"):
                codec.decode(FRAME_ID, payload)
            continue
        ours = codec.decode(FRAME_ID, payload)
        assert list(ours) == list(theirs), case.text
        for name, value in theirs.items():
            assert same_value(ours[name], value), (name, ours[name], value, payload.hex(), case.text)
        if any(isinstance(v, float) and not math.isfinite(v) for v in theirs.values()):
            # never NaN or infinity on the bus; the first bad signal in the message's order is the one named,
            # which may be a finite one outside its range before it (hypothesis found a double at 8.6e9 in
            # [-1e6, 1e6] ahead of an infinite float)
            with pytest.raises(EncodeError, match="is not finite|not a finite|is outside"):
                codec.encode("MSG", theirs)
            continue
        try:
            expected = msg.encode(theirs)
        except Exception:  # cantools: out of range, or bitstruct refusing a wide raw value
            with pytest.raises(EncodeError):
                codec.encode("MSG", theirs)
            continue
        if _out_of_range(msg, theirs):  # cantools lets a value-table entry pass its range; we do not
            with pytest.raises(EncodeError, match="is outside"):
                codec.encode("MSG", theirs)
            continue
        assert codec.encode("MSG", theirs) == expected, (theirs, case.text)


@PROPERTY
@given(case=dbc_messages(multiplexed=True), data=st.data())
def test_encode_names_page_and_signal(case: DbcCase, data: st.DataObject) -> None:
    codec, msg = _load(case)
    layout = codec.message("MSG")
    payloads = [p for p in data.draw(_payloads(msg, 20)) if _cantools_decode(msg, p) is not None]
    decoded = [codec.decode(FRAME_ID, p) for p in payloads]
    decoded = [d for d in decoded if all(not isinstance(v, float) or math.isfinite(v) for v in d.values())]
    if not decoded or not layout.is_multiplexed:
        return
    values = data.draw(st.sampled_from(decoded))
    page_signals = [n for n in values if layout.selectors(n)]
    if page_signals:
        missing = dict(values)
        gone = data.draw(st.sampled_from(page_signals))
        del missing[gone]
        with pytest.raises(EncodeError, match=rf"message MSG \(id 0x123\), page .*: missing signal\(s\) {gone}"):
            codec.encode("MSG", missing)
    foreign = [s.name for s in layout.signals if s.name not in values]
    if foreign:
        extra = dict(values)
        name = data.draw(st.sampled_from(foreign))
        extra[name] = 0
        with pytest.raises(EncodeError, match=rf"message MSG .*{name} not on the selected page \(page .*\); {name} is on "):
            codec.encode("MSG", extra)
