"""The car's own cruise control (ACC, openpilot) taking over hands the car back, as a driver override does.

With ``inputs.cruise_active`` mapped, a fresh report of it set is an override (FAULT_FLAGS bit 6,
DRIVER_OVERRIDE): the bridge sends the pedal outputs disabled in the cycle it arrives and leaves the car to
the cruise control, never a SAFE_STOP braking against it; it is not READY while the flag is set, and engages
again only on a new request edge once it clears. A stale report is no override, as for the driver's inputs;
a required one that goes silent is a DRIVER_TIMEOUT. It ends no SAFE_STOP or FAULT: only the driver does (a
flag that a failing sensor or another node can set must not release the stop's brake). Before session 9 the
bridge decoded the role and acted on nothing: two controllers on one car.
"""

from __future__ import annotations

from pathlib import Path

import can
import pytest
from cruise_drive import CRUISE_ID, cruise_dbc, cruise_document
from reference_car import Harness, engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault
from dbw_bridge.sim._frames import TxMessage, load_codec


class CruiseHarness(Harness):
    """The scripted car that also reports CRUISE_RPT every 20 ms (``cruise`` None: silent)."""

    cruise: int | None = 0
    dbc_path: Path  # set by _bridge
    _cruise_tx: TxMessage | None = None

    def run(self, seconds: float) -> list:
        out = []
        for _ in range(round(seconds / 0.01)):
            if self.cruise is not None and self.tick % 2 == 0:
                if self._cruise_tx is None:
                    self._cruise_tx = TxMessage(load_codec(self.dbc_path), "CRUISE_RPT")
                message = self._cruise_tx
                message.values["CRUISE_ACTIVE"] = self.cruise
                frame = message.frame(round(self.tick * 0.01, 6))
                self.bridge.on_frame(can.Message(arbitration_id=CRUISE_ID, data=frame.data, is_extended_id=False,
                                                 timestamp=frame.timestamp), round(self.tick * 0.01, 6))
            out += super().run(0.01)
        return out


def _bridge(tmp_path, required: bool = False) -> tuple[Bridge, type[CruiseHarness]]:
    dbc = cruise_dbc(tmp_path)
    doc = cruise_document(dbc)
    if required:
        doc["inputs"]["cruise_active"]["required"] = True
    harness = type("Cruise", (CruiseHarness,), {"dbc_path": dbc})
    return Bridge(config_from_mapping(doc, "cruise.yaml")), harness


def _pedals(cycle) -> tuple[float, float, int, int]:
    t, b = cycle.signals("THROTTLE_CMD"), cycle.signals("BRAKE_CMD")
    return t["THROTTLE_PEDAL_CMD"], b["BRAKE_PEDAL_CMD"], t["THROTTLE_ENABLE"], b["BRAKE_ENABLE"]


def test_the_cruise_control_taking_over_hands_the_car_back_in_the_cycle_it_is_reported(tmp_path):
    bridge, harness = _bridge(tmp_path)
    h = engaged(bridge, 36.0, harness=harness)
    h.inputs.TARGET_SPEED = 12.0  # the bridge is pushing: throttle on
    h.run(1.0)
    assert h.cycles[-1].command.throttle_pct > 0
    h.cruise = 1
    (cycle,) = h.run(0.01)  # the report arrives in this cycle (every 20 ms, on an even tick)
    assert cycle.state == DbwState.OFF
    assert bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE
    assert _pedals(cycle) == (0.0, 0.0, 0, 0)  # both outputs disabled: the car is the cruise control's
    for cycle in h.run(1.0):
        assert cycle.state == DbwState.OFF and cycle.command.throttle_pct == cycle.command.brake_pct == 0.0


def test_no_ready_while_it_drives_and_a_new_request_edge_after_it_stops(tmp_path):
    bridge, harness = _bridge(tmp_path)
    h = engaged(bridge, 36.0, harness=harness)
    h.cruise = 1
    h.run(0.5)
    h.inputs.ENGAGE_REQUEST = 0
    h.run(0.2)
    h.inputs.ENGAGE_REQUEST = 1  # a request edge while the cruise control drives: refused
    assert all(c.state == DbwState.OFF for c in h.run(1.0))
    h.cruise = 0
    after = h.run(2.0)  # fault_hold (1 s) after the last override, READY again; the old request is no edge
    assert after[-1].state == DbwState.READY
    h.inputs.ENGAGE_REQUEST = 0
    h.run(0.1)
    h.inputs.ENGAGE_REQUEST = 1
    assert h.run(0.1)[-1].state == DbwState.ENGAGED


def test_a_stale_report_is_no_override(tmp_path):
    bridge, harness = _bridge(tmp_path)
    h = engaged(bridge, 36.0, harness=harness)
    h.cruise = 1
    h.run(0.02)
    assert bridge.state is DbwState.OFF
    h.cruise = None  # its last report said "set", then silence: after its timeout it says nothing
    h.run(2.0)
    assert bridge.state is DbwState.READY and not bridge.last_cycle.faults  # optional: a silence is no fault


def test_a_required_report_gone_silent_is_a_driver_timeout(tmp_path):
    bridge, harness = _bridge(tmp_path, required=True)
    h = engaged(bridge, 36.0, harness=harness)
    h.cruise = None
    cycles = h.run(0.5)
    assert bridge.last_cycle.faults & Fault.DRIVER_TIMEOUT
    assert cycles[-1].state == DbwState.SAFE_STOP


@pytest.mark.parametrize("flag", [1, 0])
def test_the_error_path_honours_it_too(tmp_path, monkeypatch, flag):
    """Engaged, the cruise control's report arrives and the cycle's processing raises: handed back (OFF), not
    FAULT."""
    bridge, harness = _bridge(tmp_path)
    h = engaged(bridge, 36.0, harness=harness)
    if h.tick % 2:
        h.run(0.01)  # the next cycle receives a cruise report before its step
    h.cruise = flag
    monkeypatch.setattr(bridge.supervisor, "assess", lambda now: 1 / 0)
    cycles = h.run(0.01)
    assert bridge.state is (DbwState.OFF if flag else DbwState.FAULT)
    assert bool(bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE) == bool(flag)
    assert cycles[-1].command.throttle_pct == 0.0


def _brake(cycle) -> float:
    return cycle.signals("BRAKE_CMD")["BRAKE_PEDAL_CMD"]


@pytest.mark.parametrize("stop", [DbwState.SAFE_STOP, DbwState.FAULT])
def test_it_does_not_end_a_stop(tmp_path, monkeypatch, stop):
    """Only the driver ends SAFE_STOP and FAULT: a cruise flag (which a failing sensor or another node can set
    as well) is not the driver's foot, and the stop's brake stays on."""
    bridge, harness = _bridge(tmp_path)
    h = engaged(bridge, 36.0, harness=harness)
    if stop is DbwState.SAFE_STOP:
        h.silenced.add("VEHICLE_SPEED_RPT")  # the speed times out
    else:
        monkeypatch.setattr(bridge.supervisor, "assess", lambda now: 1 / 0)  # every cycle fails
    h.run(0.3)
    assert bridge.state is stop
    h.cruise = 1
    cycles = h.run(1.0)
    assert all(c.state == stop for c in cycles)
    assert _brake(cycles[-1]) > 0 and cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 1
