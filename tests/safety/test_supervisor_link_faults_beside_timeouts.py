"""The link faults (E2E, transmit-ID conflict) are reported beside the faults found before them in the same
cycle: a cycle reports every fault it has. Kills `Supervisor.assess` 296 and 309 (``faults |= E2E``,
``faults |= TX_CONFLICT`` -> ``faults =``: the timeouts of that cycle lost from FAULT_FLAGS).
Driven with the scripted reference car (cantools, bitwise CRC); FAULT_FLAGS decoded with cantools.
"""

from __future__ import annotations

import can
from reference_car import Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault


def ready_car() -> Harness:
    h = Harness(Bridge(load_reference_config()))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = 36.0, 1, 10.0
    h.run(0.3)
    assert h.bridge.last_cycle.faults == 0
    return h


def flags(h: Harness) -> int:
    """FAULT_FLAGS of the latest DBW_STATUS frame (sent every other cycle)."""
    status = next(c for c in reversed(h.cycles) if c.by_name("DBW_STATUS") is not None)
    return status.signals("DBW_STATUS")["FAULT_FLAGS"]


def test_an_e2e_fault_is_reported_beside_the_timeout_of_the_same_message():
    h = ready_car()
    h.corrupt.add("VEHICLE_SPEED_RPT")  # every speed frame rejected: E2E after 3, the speed times out after 5
    h.run(0.2)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.E2E and faults & Fault.SPEED_TIMEOUT, faults
    h.run(0.02)
    assert flags(h) & (Fault.E2E | Fault.SPEED_TIMEOUT) == Fault.E2E | Fault.SPEED_TIMEOUT


def test_a_transmit_id_conflict_is_reported_beside_a_timeout():
    h = ready_car()
    h.silenced.add("GEAR_RPT")
    throttle_id = h.cycles[-1].by_name("THROTTLE_CMD").arbitration_id
    h.run(0.2)
    h.bridge.on_frame(can.Message(arbitration_id=throttle_id, is_extended_id=False, data=bytes(8)), h.t)
    h.run(0.02)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.TX_CONFLICT and faults & Fault.GEAR_TIMEOUT, faults
    assert flags(h) & (Fault.TX_CONFLICT | Fault.GEAR_TIMEOUT) == Fault.TX_CONFLICT | Fault.GEAR_TIMEOUT
