"""On the error path too, the driver's flags are read whatever their verdict: a brake switch or a
disengage button carried in a frame whose validity flag is unset (the frame's other values voided) still
takes the car back, as it does in a cycle that runs (docs/safety.md: the driver wins over every other
condition; the override reads the fresh sample itself).

A DBC variant puts BRAKE_SW and DISENGAGE_SW on VEHICLE_SPEED_RPT beside SPEED_VALID; with SPEED_VALID
0 every other role of that frame is implausible on arrival.
"""

from __future__ import annotations

import can
import pytest
from dbc_variant import variant_document
from reference_car import DB, Harness, engaged, protect

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState

VALID = ' SG_ SPEED_VALID : 18|1@1+ (1,0) [0|1] "" DBW_BRIDGE'
EXTRA = VALID + '\n SG_ BRAKE_SW : 19|1@1+ (1,0) [0|1] "" DBW_BRIDGE\n SG_ DISENGAGE_SW : 20|1@1+ (1,0) [0|1] "" DBW_BRIDGE'
SPEED_ID = DB.get_message_by_name("VEHICLE_SPEED_RPT").frame_id


class SwitchHarness(Harness):
    """The scripted car with the two switches on VEHICLE_SPEED_RPT (bits 19 and 20)."""

    switches = 0  # bit 0: BRAKE_SW, bit 1: DISENGAGE_SW

    def frame(self, name: str) -> can.Message:
        msg = super().frame(name)
        if msg.arbitration_id != SPEED_ID or not self.switches:
            return msg
        payload = bytearray(msg.data)
        payload[2] |= self.switches << 3
        counter = (self.counters[name] - 1) % 16
        return can.Message(arbitration_id=SPEED_ID, is_extended_id=False, data=protect(SPEED_ID, payload, counter),
                           timestamp=self.t)


@pytest.mark.parametrize("switch", [1, 2], ids=["brake_pressed", "disengage_button"])
def test_a_switch_in_a_voided_frame_takes_the_car_back_when_every_cycle_fails(tmp_path, monkeypatch, switch):
    doc = variant_document(tmp_path, VALID, EXTRA)
    doc["inputs"]["brake_pressed"] = {"message": "VEHICLE_SPEED_RPT", "signal": "BRAKE_SW", "required": True}
    doc["inputs"]["disengage_button"] = {"message": "VEHICLE_SPEED_RPT", "signal": "DISENGAGE_SW", "required": True}
    bridge = Bridge(config_from_mapping(doc, "x.yaml"))
    h = engaged(bridge, 36.0)
    h.__class__ = SwitchHarness
    monkeypatch.setattr(bridge.supervisor, "assess", lambda now: 1 / 0)
    h.run(0.3)
    assert bridge.state is DbwState.FAULT
    h.inputs.SPEED_VALID = 0
    h.switches = switch
    h.run(0.03)
    assert not bridge.supervisor.samples.ok["brake_pressed" if switch == 1 else "disengage_button"]  # voided
    assert bridge.state is DbwState.OFF
    assert h.cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
