"""The transmit-ID conflict monitor tells an extended ID from a standard one with the same number.

With THROTTLE_CMD on the extended ID 0x200 (a DBC variant), a foreign extended 0x200 frame is another
sender on our ID (TX_CONFLICT, SAFE_STOP), and a standard 0x200 frame is someone else's message, no
conflict. A monitor keyed by the number alone would get both wrong.
"""

from __future__ import annotations

import can
from dbc_variant import variant_document
from reference_car import CYCLE, engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

EXTENDED_0X200 = str(0x200 | 0x80000000)  # a DBC names an extended ID with bit 31 set


def engaged_with_extended_throttle_output(tmp_path):
    doc = variant_document(tmp_path, "BO_ 512 THROTTLE_CMD:", f"BO_ {EXTENDED_0X200} THROTTLE_CMD:")
    text = (tmp_path / "variant.dbc").read_text(encoding="ascii")
    for line in ('BA_ "GenMsgCycleTime" BO_ 512 ', "CM_ SG_ 512 "):  # its cycle time and comments too
        assert line in text
        text = text.replace(line, line.replace("512", EXTENDED_0X200))
    (tmp_path / "variant.dbc").write_text(text, encoding="ascii")
    config = config_from_mapping(doc, "x.yaml")
    assert config.messages["THROTTLE_CMD"].is_extended_id
    return engaged(Bridge(config), 50.0)


def foreign(h, extended: bool) -> None:
    h.bridge.on_frame(can.Message(arbitration_id=0x200, is_extended_id=extended, data=bytes(8), timestamp=h.t), h.t)
    h.run(CYCLE)


def test_a_foreign_frame_on_our_extended_id_is_a_conflict(tmp_path):
    h = engaged_with_extended_throttle_output(tmp_path)
    assert all(f.is_extended_id for c in h.cycles for f in c.frames if f.arbitration_id == 0x200)
    foreign(h, extended=True)
    assert h.bridge.last_cycle.faults & Fault.TX_CONFLICT
    assert h.bridge.state is DbwState.SAFE_STOP


def test_a_standard_frame_with_the_same_number_is_not_ours(tmp_path):
    h = engaged_with_extended_throttle_output(tmp_path)
    for _ in range(10):
        foreign(h, extended=False)
    assert not h.bridge.last_cycle.faults & Fault.TX_CONFLICT
    assert h.bridge.state is DbwState.ENGAGED
