"""While a cross-check (here: DIRECTION against the speed) is latched, speed, pitch and LONG_ACCEL are
not usable: the cycle record, what replay writes, shows no speed (NaN) and no pitch (0), and the latch
ends exactly ``fault_hold`` after the last inconsistent cycle. Kills `Supervisor.assess` 272 (the hold
``>=`` -> ``>``) and 275-278, 281 (speed or pitch left usable during the latch).
Driven with the scripted reference car (cantools, bitwise CRC); times binary-exact (0.5 s and 1.5 s).
"""

from __future__ import annotations

import math

from reference_car import CYCLE, Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault

PITCH_DEG = 2.0


def test_a_cross_check_latch_takes_speed_and_pitch_out_of_use_for_exactly_fault_hold():
    h = Harness(Bridge(load_reference_config()))
    assert h.bridge.config.safety.fault_hold == 1.0
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED = 36.0, 10.0
    h.inputs.DIRECTION = 0  # STANDSTILL at 36 km/h: inconsistent
    h.inputs.PITCH_ANGLE = PITCH_DEG
    h.inputs.LONG_ACCEL = 9.80665 * math.sin(math.radians(PITCH_DEG))
    h.run(0.51)  # ticks 0..50: the last inconsistent cycle is t = 0.5
    assert h.cycles[-1].t == 0.5
    h.inputs.DIRECTION = 1  # FORWARD from tick 51 on
    for _ in range(99):  # t = 0.51 .. 1.49: latched
        h.run(CYCLE)
        record = h.bridge.last_cycle
        assert record.faults & Fault.IMPLAUSIBLE
        assert math.isnan(record.speed) and record.pitch == 0.0
    assert h.cycles[-1].t == 1.49
    h.run(CYCLE)  # t = 1.5: exactly fault_hold after the last inconsistent cycle
    assert h.cycles[-1].t == 1.5
    record = h.bridge.last_cycle
    assert not record.faults & Fault.IMPLAUSIBLE, record.faults
    assert record.speed == 10.0 and record.pitch == math.radians(PITCH_DEG)
