"""The car's own cruise control taking over is read whatever its sample's verdict, as the driver's switches
are: a CRUISE_ACTIVE carried in a frame whose validity flag is unset (the frame's other values voided) still
hands the car back, in a cycle that runs and in one whose processing raises (docs/safety.md: the override
reads the fresh sample itself).

A DBC variant puts CRUISE_SW on VEHICLE_SPEED_RPT beside SPEED_VALID (bit 21, beside the switches of
test_supervisor_failed_cycle_voided_flags.py); with SPEED_VALID 0 every other role of that frame is
implausible on arrival.
"""

from __future__ import annotations

import pytest
from dbc_variant import variant_document
from reference_car import engaged
from test_supervisor_failed_cycle_voided_flags import VALID, SwitchHarness

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

EXTRA = VALID + '\n SG_ CRUISE_SW : 21|1@1+ (1,0) [0|1] "" DBW_BRIDGE'
CRUISE_SW = 4  # SwitchHarness.switches bit 2: bit 21 of the frame


@pytest.mark.parametrize("path", ["cycle", "error"])
def test_cruise_active_in_a_voided_frame_hands_the_car_back(tmp_path, monkeypatch, path):
    doc = variant_document(tmp_path, VALID, EXTRA)
    doc["inputs"]["cruise_active"] = {"message": "VEHICLE_SPEED_RPT", "signal": "CRUISE_SW"}
    bridge = Bridge(config_from_mapping(doc, "x.yaml"))
    h = engaged(bridge, 36.0)
    h.__class__ = SwitchHarness
    h.inputs.SPEED_VALID = 0
    h.switches = CRUISE_SW  # in the next VEHICLE_SPEED_RPT, received before the next step
    if path == "error":
        monkeypatch.setattr(bridge.supervisor, "assess", lambda now: 1 / 0)
    h.run(0.01)
    assert not bridge.supervisor.samples.ok["cruise_active"]  # voided with the frame
    assert bridge.state is DbwState.OFF
    assert bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE
    assert h.cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
