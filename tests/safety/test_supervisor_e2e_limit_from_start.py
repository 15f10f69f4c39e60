"""``e2e_error_limit`` consecutive rejected frames of a required message are an E2E fault, counted from the
bridge's start as from any good frame: two rejected speed frames right after start-up are no E2E fault,
three are. Kills `Supervisor.guard_messages` 2 (every count starting at 1).
Driven with the scripted reference car (cantools, bitwise CRC; the corrupted frames carry a wrong CRC).
"""

from __future__ import annotations

import pytest
from reference_car import CYCLE, Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault


@pytest.mark.parametrize("rejected", [1, 2, 3, 4])
def test_rejected_speed_frames_from_start_up_are_an_e2e_fault_from_the_limit_on(rejected):
    h = Harness(Bridge(load_reference_config()))
    limit = h.bridge.config.safety.e2e_error_limit
    assert limit == 3
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = 36.0, 1, 10.0
    h.corrupt.add("VEHICLE_SPEED_RPT")  # one frame a cycle, from the first one
    e2e = []
    for _ in range(rejected):
        h.run(CYCLE)
        e2e.append(bool(h.bridge.last_cycle.faults & Fault.E2E))
    assert e2e == [n >= limit for n in range(1, rejected + 1)]
