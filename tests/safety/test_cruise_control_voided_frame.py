"""The car's own cruise control taking over is read whatever its sample's verdict, as the driver's switches
are: a CRUISE_ACTIVE carried in a frame whose validity flag is unset (the frame's other values voided) still
hands the car back, in a cycle that runs and in one whose processing raises (docs/safety.md: the override
reads the fresh sample itself).

A DBC variant puts CRUISE_SW on VEHICLE_SPEED_RPT beside SPEED_VALID; with SPEED_VALID 0 every other role
of that frame is implausible on arrival.
"""

from __future__ import annotations

import can
import pytest
from dbc_variant import variant_document
from reference_car import DB, Harness, engaged, protect

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

VALID = ' SG_ SPEED_VALID : 18|1@1+ (1,0) [0|1] "" DBW_BRIDGE'
EXTRA = VALID + '\n SG_ CRUISE_SW : 21|1@1+ (1,0) [0|1] "" DBW_BRIDGE'
SPEED_ID = DB.get_message_by_name("VEHICLE_SPEED_RPT").frame_id


class CruiseSwitchHarness(Harness):
    """The scripted car with CRUISE_SW on VEHICLE_SPEED_RPT (bit 21)."""

    cruise = 0

    def frame(self, name: str) -> can.Message:
        msg = super().frame(name)
        if msg.arbitration_id != SPEED_ID or not self.cruise:
            return msg
        payload = bytearray(msg.data)
        payload[2] |= 1 << 5
        counter = (self.counters[name] - 1) % 16
        return can.Message(arbitration_id=SPEED_ID, is_extended_id=False, data=protect(SPEED_ID, payload, counter),
                           timestamp=self.t)


@pytest.mark.parametrize("path", ["cycle", "error"])
def test_cruise_active_in_a_voided_frame_hands_the_car_back(tmp_path, monkeypatch, path):
    doc = variant_document(tmp_path, VALID, EXTRA)
    doc["inputs"]["cruise_active"] = {"message": "VEHICLE_SPEED_RPT", "signal": "CRUISE_SW"}
    bridge = Bridge(config_from_mapping(doc, "x.yaml"))
    h = engaged(bridge, 36.0)
    h.__class__ = CruiseSwitchHarness
    h.inputs.SPEED_VALID = 0
    h.cruise = 1  # in the next VEHICLE_SPEED_RPT, received before the next step
    if path == "error":
        monkeypatch.setattr(bridge.supervisor, "assess", lambda now: 1 / 0)
    h.run(0.01)
    assert not bridge.supervisor.samples.ok["cruise_active"]  # voided with the frame
    assert bridge.state is DbwState.OFF
    assert bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE
    assert h.cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
