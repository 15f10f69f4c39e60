"""Each E2E scheme states the payload bits it writes (``E2EScheme.writes``); checked against what
``apply`` actually changes in random payloads, for every scheme over its options."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st

from dbw_bridge.e2e import make_scheme


def written_by_apply(scheme, dlc: int, seed: int) -> int:
    """The bits ``apply`` changed in 64 random payloads, each counter value in turn (the oracle: a bit it
    writes and never changed in 64 frames has odds of 2**-64)."""
    rng = random.Random(seed)
    modulus = scheme.counter_modulus
    changed = 0
    for trial in range(64):
        payload = bytearray(rng.getrandbits(8) for _ in range(dlc))
        buf = bytearray(payload)
        scheme.apply(0x123, buf, trial % modulus if modulus else None)
        changed |= int.from_bytes(buf, "little") ^ int.from_bytes(payload, "little")
    return changed


def test_the_default_layouts():
    assert make_scheme("crc8_j1850", 8).writes == 0xFF0F << 48  # counter nibble in byte 6, checksum byte 7
    assert make_scheme("toyota", 8).writes == 0xFF << 56
    assert make_scheme("autosar_p01", 8, data_id=0x1234).writes == 0x0FFF  # CRC byte 0, counter low nibble 1
    assert make_scheme("autosar_p02", 8, data_id_list=list(range(16))).writes == 0x0FFF
    assert make_scheme("autosar_p05", 8, data_id=0x1234).writes == 0xFFFFFF
    assert make_scheme("none", 8).writes == 0


@st.composite
def schemes(draw):
    dlc = draw(st.integers(3, 64))
    name = draw(st.sampled_from(["crc8_j1850", "toyota", "autosar_p01", "autosar_p02", "autosar_p05"]))
    options: dict = {}
    if name == "crc8_j1850":
        cks, ctr = draw(st.lists(st.integers(0, dlc - 1), min_size=2, max_size=2, unique=True))
        options = {"checksum_byte": cks, "counter_byte": ctr}
    elif name == "autosar_p01":
        length = 8 * draw(st.integers(2, dlc))
        mode = draw(st.sampled_from(["both", "alt", "low", "nibble"]))
        crc = 8 * draw(st.integers(0, length // 8 - 1))
        ctr = draw(st.sampled_from([b for b in range(0, length, 4) if b // 8 != crc // 8]))
        options = {"data_id": draw(st.integers(0, 0x0FFF)), "data_id_mode": mode, "crc_offset": crc,
                   "counter_offset": ctr, "data_length": length}
        if mode == "nibble":
            free = [b for b in range(0, length, 4) if b // 8 != crc // 8 and b != ctr]
            options["data_id_nibble_offset"] = draw(st.sampled_from(free))
    elif name == "autosar_p02":
        options = {"data_id_list": draw(st.lists(st.integers(0, 255), min_size=16, max_size=16)),
                   "data_length": 8 * draw(st.integers(2, dlc))}
    elif name == "autosar_p05":
        length = 8 * draw(st.integers(3, dlc))
        options = {"data_id": draw(st.integers(0, 0xFFFF)), "offset": 8 * draw(st.integers(0, length // 8 - 3)),
                   "data_length": length}
    return make_scheme(name, dlc, **options), dlc


@settings(max_examples=300, deadline=None)
@given(schemes(), st.integers(0, 2**32))
def test_a_scheme_writes_exactly_the_bits_it_states(scheme_dlc, seed):
    scheme, dlc = scheme_dlc
    assert scheme.writes == written_by_apply(scheme, dlc, seed), (scheme.name, dict(scheme.options))
